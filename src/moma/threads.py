"""How many CPU threads moma's torch uses: one place for the default (issue 19).

PyTorch's CPU kernels run one OpenMP thread per core by default, and OpenMP's idle threads spin
while they wait for the next parallel region. When another process holds a core (a second seed
in another terminal, a sweep beside a test run) every parallel region waits for a descheduled
thread, and moma ran 2x to 14x slower. moma's networks are small (256 x 256 at most, batches of
32 to 1024), so a second thread buys little even on an idle machine; see DEFAULT_THREADS for what
was measured (benchmarks/threads.py measures it again).

    from moma.threads import configure_threads
    configure_threads()          # MOMA_THREADS, else the default; returns the count set

``MOMA_THREADS=N`` overrides the default everywhere moma picks a thread count.
"""

from __future__ import annotations

import os
import sys

from moma.errors import ConfigError

#: The environment variable that overrides the default number of threads per process.
ENV_VAR = "MOMA_THREADS"

#: Threads per process unless MOMA_THREADS says otherwise.
DEFAULT_THREADS = 1

# OpenMP variables that mean "threads": set with torch's count so that a process started from this
# one (a spawned worker, a subprocess) begins with the same number instead of one per core.
_COUNT_VARS = ("OMP_NUM_THREADS", "MKL_NUM_THREADS")


def available_cores() -> int:
    """Cores this process may run on (its CPU affinity, where the OS has one)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def _parse(value: str, where: str) -> int:
    try:
        n = int(value)
    except ValueError:
        n = 0
    if n < 1:
        raise ConfigError(f"{where} must be a whole number of threads, at least 1, got {value!r}")
    return n


def default_threads() -> int:
    """Threads for one process: $MOMA_THREADS when set, else DEFAULT_THREADS (never more than
    the cores available)."""
    value = os.environ.get(ENV_VAR, "").strip()
    n = _parse(value, ENV_VAR) if value else DEFAULT_THREADS
    return min(n, available_cores())


def threads_per_worker(workers: int, cores: int | None = None) -> int:
    """Threads for each of ``workers`` processes sharing ``cores`` (default: this process's):
    the default, cut so that all workers together never use more threads than cores; at least 1."""
    if workers < 1:
        raise ConfigError(f"workers must be at least 1, got {workers!r}")
    cores = available_cores() if cores is None else cores
    return max(1, min(default_threads(), cores // workers))


def configure_threads(n: int | None = None) -> int:
    """Set this process's torch threads to ``n`` (default: ``default_threads()``) and the OpenMP
    variables its children inherit. Returns the count set."""
    n = default_threads() if n is None else _parse(str(n), "configure_threads: n")
    for var in _COUNT_VARS:
        os.environ[var] = str(n)
    import torch

    torch.set_num_threads(n)
    return n


def thread_settings() -> dict:
    """What this process runs with, for a run's config record."""
    torch = sys.modules.get("torch")
    return {
        "threads": torch.get_num_threads() if torch is not None else None,
        "wait_policy": os.environ.get("OMP_WAIT_POLICY", "default"),
        "cores": available_cores(),
        "moma_threads": os.environ.get(ENV_VAR),
    }
