"""tomllib (Python >= 3.11) or its backport tomli: the one import every TOML reader here uses."""
import sys

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

__all__ = ["tomllib"]
