"""How many CPUs this process may really use, and OpenMP settings for shared machines.

Imported by rheompm/__init__.py before the C++ core: the OpenMP runtime reads its environment once,
when the core is loaded. A thread that shares its core with another busy process is descheduled for
whole time slices; the other threads then wait at every barrier of the step. Spinning there (OpenMP's
default for a while at each barrier) only takes CPU time from the thread that is late, so unless the
user chose a wait policy, threads wait passively (docs/performance.md, "Shared CPUs")."""
from __future__ import annotations

import math
import os
import time
import warnings

#: Set before the OpenMP runtime starts, unless the user set any of them.
_WAIT_VARIABLES = ("OMP_WAIT_POLICY", "GOMP_SPINCOUNT", "KMP_BLOCKTIME")


def set_wait_policy() -> None:
    if not any(name in os.environ for name in _WAIT_VARIABLES):
        os.environ["OMP_WAIT_POLICY"] = "PASSIVE"


def usable_cpus() -> int:
    """CPUs this process may run on: its affinity mask, capped by a cgroup CPU quota (containers)."""
    n = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    quota = cgroup_cpu_quota()
    if quota is not None:
        n = min(n, max(1, math.floor(quota)))
    return max(1, n)


def cgroup_cpu_quota(root: str = "/sys/fs/cgroup", membership: str = "/proc/self/cgroup") -> float | None:
    """CPUs' worth of time per period the process's cgroups allow (the tightest of its cgroup and every
    ancestor, cgroup v2 cpu.max or v1 cpu.cfs_quota_us / cpu.cfs_period_us); None when unlimited or
    unknown. ``membership`` lines are ``ID:CONTROLLERS:PATH`` (v2: ``0::PATH``)."""
    try:
        with open(membership) as f:
            lines = [line.rstrip("\n").split(":", 2) for line in f if line.count(":") >= 2]
    except OSError:
        lines = []
    # Where to look: (directory of the cgroup tree, the process's path in it, v2?). The tree's own root
    # is also read: inside a container the process's path is often not visible, its root is its cgroup.
    places = []
    for _, controllers, path in lines:
        if controllers == "":
            places += [(root, path, True), (os.path.join(root, "unified"), path, True)]
        elif "cpu" in controllers.split(","):
            places += [(os.path.join(root, controllers), path, False), (os.path.join(root, "cpu"), path, False)]
    if not places:
        places = [(root, "/", True), (os.path.join(root, "cpu"), "/", False)]
    limits = []
    for base, path, v2 in places:
        parts = [p for p in path.split("/") if p]
        for depth in range(len(parts), -1, -1):
            directory = os.path.join(base, *parts[:depth])
            try:
                if v2:
                    quota, period = read_text(directory, "cpu.max").split()[:2]
                    if quota != "max":
                        limits.append(int(quota) / int(period))
                else:
                    quota = int(read_text(directory, "cpu.cfs_quota_us"))
                    period = int(read_text(directory, "cpu.cfs_period_us"))
                    if quota > 0 and period > 0:
                        limits.append(quota / period)
            except (OSError, ValueError, ZeroDivisionError):
                continue
    return min(limits) if limits else None


def _cpu_times() -> dict[int, tuple[int, int]]:
    """(busy, total) jiffies per CPU from /proc/stat."""
    out = {}
    with open("/proc/stat") as f:
        for line in f:
            if line.startswith("cpu") and line[3].isdigit():
                name, *fields = line.split()
                values = [int(v) for v in fields[:8]]
                idle = values[3] + values[4]  # idle + iowait
                out[int(name[3:])] = (sum(values) - idle, sum(values))
    return out


def busy_elsewhere(interval: float = 0.1) -> float:
    """CPUs' worth of work other processes did on our CPUs over ``interval`` seconds (this process
    sleeps meanwhile); 0 where /proc/stat is not available."""
    try:
        mine = os.sched_getaffinity(0)
        before = _cpu_times()
        time.sleep(interval)
        after = _cpu_times()
    except (OSError, AttributeError, ValueError, IndexError):
        return 0.0
    busy = 0.0
    for cpu in mine:
        if cpu in before and cpu in after:
            total = after[cpu][1] - before[cpu][1]
            if total > 0:
                busy += (after[cpu][0] - before[cpu][0]) / total
    return busy


def default_threads() -> int:
    """The usable CPUs that other processes leave idle right now (at least 1)."""
    usable = usable_cpus()
    if usable == 1:
        return 1
    return max(1, min(usable, math.floor(usable - busy_elsewhere() + 0.5)))


#: Particles per thread below which a second thread costs more than it gains: each of the step's ~10
#: barriers wakes sleeping threads (passive waiting), ~0.1 ms per step. Measured on 2 cores
#: (docs/performance.md, "Quiet sitting 2026-12-25"): 8,192 particles run faster on one thread, 16,384 on two.
PARTICLES_PER_THREAD = 8192


def threads_for_work(particles: int, cap: int) -> int:
    """Threads worth using for ``particles`` particles, at most ``cap`` (the count chosen for the run)."""
    return max(1, min(cap, particles // PARTICLES_PER_THREAD))


def choose_threads(requested: int | None) -> int:
    """The thread count for a run: ``requested`` capped at the usable CPUs (with a warning), or the
    default above when None."""
    if requested is None:
        return default_threads()
    if requested < 1:
        from ..errors import InputError

        raise InputError(f"--threads must be >= 1, got {requested}")
    usable = usable_cpus()
    if requested > usable:
        warnings.warn(f"--threads {requested}: this process may use {usable} CPU(s); using {usable} threads",
                      stacklevel=2)
        return usable
    return requested


def read_text(directory: str, name: str) -> str:
    with open(os.path.join(directory, name)) as f:
        return f.read()
