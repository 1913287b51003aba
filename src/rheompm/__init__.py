"""rheompm: a second-order (GS4) Material Point Method for viscoelastic liquids with phase change."""
from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("rheompm")
except PackageNotFoundError:  # running from a source tree without installation
    __version__ = "0.0.0+unknown"

from .runtime.cpus import set_wait_policy  # noqa: E402

set_wait_policy()  # before the C++ core (and its OpenMP runtime) is loaded

from .physics import gs4  # noqa: E402

__all__ = ["gs4", "__version__"]
