"""Suite-wide settings. Under pytest-xdist (`-n N`) each worker gets its share of the CPUs as its OpenMP
thread count, unless OMP_NUM_THREADS is set: N workers with every CPU each would oversubscribe the
machine, and an OpenMP thread that loses its core stalls the others at every barrier of a step.
This runs before any test module imports rheompm (the OpenMP runtime reads its environment once)."""
import os

_workers = int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1"))
if _workers > 1 and "OMP_NUM_THREADS" not in os.environ:
    os.environ["OMP_NUM_THREADS"] = str(max(1, len(os.sched_getaffinity(0)) // _workers))
