"""How many CPU threads moma's torch uses: the one place for the default.

PyTorch's CPU kernels run one OpenMP thread per core by default, and OpenMP's idle threads spin
while they wait for the next parallel region. When another process holds a core (a second seed
in another terminal, a sweep beside a test run) every parallel region waits for a descheduled
thread: moma ran 2x to 14x slower. moma's networks are small (256 x 256 at most, batches of 32
to 1024): a second thread buys nothing to 1.5x on an idle machine and costs 2x-4x on a shared
one, so moma runs one thread per process unless told otherwise (what was measured:
DEFAULT_THREADS).

    from moma.threads import configure_threads
    configure_threads()          # MOMA_THREADS, else the default; returns the count set

Call it before torch is imported where you can (an entry point's first line): OpenMP reads its
wait policy (``OMP_WAIT_POLICY``) once, when torch loads, and ignores later changes. ``MOMA_THREADS=N``
overrides the default wherever moma picks a thread count; benchmarks/threads.py measures the
choice again on any machine.
"""

from __future__ import annotations

import os
import sys

from moma.errors import ConfigError

#: The environment variable that overrides the default number of threads per process.
ENV_VAR = "MOMA_THREADS"

#: Threads per process unless MOMA_THREADS says otherwise. One: benchmarks/threads.py on a 2-core
#: AMD EPYC (KVM), torch 2.13, 2025 (rates; "2": OpenMP's own wait; "2p": OMP_WAIT_POLICY=PASSIVE;
#: "busy": beside one Python busy loop; "pair": two 1-thread processes at once, each over one alone):
#:
#:   learner (unit)             idle: 1 / 2 / 2p        busy: 1 / 2 / 2p       pair
#:   BC batch 32 (updates/s)    1451 / 1260 / 883       1442 / 363 / 985       1.02, 0.98
#:   AdVIL batch 1024 (upd/s)   25.5 / 38.9 / 37.4      25.8 / 12.4 / 23.0     1.00, 0.97
#:   SQIL Pendulum (env st/s)   71.2 / 84.5 / 64.1      62.7 / 25.3 / 55.4     0.89, 0.88
#:   AdRIL Pendulum (env st/s)  65.8 / 86.2 / 59.3      63.6 / 23.2 / 54.6     1.08, 1.06
#:   DAgger CartPole (grad/s)   984 / 901 / 706         989 / 253 / 712        1.00, 0.99
#:
#: Beside a busy process one thread is the best setting for every learner (two threads: 2x-4x
#: slower; 10x and more in runs where two other processes ran), and two moma processes started
#: together keep about 90% or more each (SQIL's 0.88 is within the 10% that two 1-thread
#: processes alone differ by here).
#: On an idle machine a second thread pays for AdVIL's batch of 1024 (1.5x) and SAC (1.2x-1.3x),
#: only with OpenMP's spinning wait, which is what collapses on a shared machine; no one setting
#: is within 10% of the best in both for those three. MOMA_THREADS=2 is the choice for a machine
#: known to be idle.
#:
#: A load-adaptive count (two threads while the machine is idle, one beside a busy process) would
#: be near the best in both, but a run's numbers depend on its thread count: from one seed BC and
#: AdVIL learn different weights at 1 and 2 threads, the same at 2 and 2
#: (benchmarks/thread_numbers.py). The count is therefore fixed for a whole run and recorded, so
#: that a seed gives the same numbers whatever else the machine runs.
DEFAULT_THREADS = 1

#: The wait policy moma asks OpenMP for when torch has not loaded yet ($OMP_WAIT_POLICY, if set,
#: is kept): idle threads sleep instead of spinning. With one thread it changes nothing; with
#: MOMA_THREADS=2 beside a busy process it is 1.9x-2.8x faster than OpenMP's own wait, and on an
#: idle machine 0.7x-0.96x of it (the table above: 2p against 2). A safety net for those who ask
#: for more threads; OMP_WAIT_POLICY=ACTIVE gives the spinning back.
WAIT_POLICY = "PASSIVE"

# Variables OpenMP and MKL read for their thread counts: set with torch's, so that a process
# started from this one (a spawned worker, a subprocess) begins with the same count instead of one
# thread per core.
_COUNT_VARS = ("OMP_NUM_THREADS", "MKL_NUM_THREADS")

# $OMP_WAIT_POLICY as moma found it, and the policy OpenMP runs with once configure_threads has
# run (None before): if torch loaded first, the one it was started with, which moma can no
# longer change.
_POLICY_FOUND = os.environ.get("OMP_WAIT_POLICY")
_policy_in_effect: str | None = None
_OPENMP_DEFAULT = "default"  # libgomp's: spin a while, then sleep


def available_cores() -> int:
    """Cores this process may run on (its CPU affinity, where the OS has one)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def _parse(value: object, where: str) -> int:
    try:
        n = int(str(value).strip())
    except ValueError:
        n = 0
    if isinstance(value, bool) or n < 1:
        raise ConfigError(f"{where} must be a whole number of threads, at least 1, got {value!r}")
    return n


def default_threads() -> int:
    """Threads for one process: $MOMA_THREADS when set, else DEFAULT_THREADS; never more than
    the cores this process may use."""
    value = os.environ.get(ENV_VAR, "").strip()
    n = _parse(value, f"${ENV_VAR}") if value else DEFAULT_THREADS
    return min(n, available_cores())


def threads_per_worker(workers: int, cores: int | None = None) -> int:
    """Threads for each of ``workers`` processes sharing ``cores`` (default: this process's):
    ``default_threads()``, cut so that the workers together never run more threads than there
    are cores; at least 1 (more workers than cores: one thread each, the OS shares the cores)."""
    workers = _parse(workers, "workers")
    cores = available_cores() if cores is None else _parse(cores, "cores")
    return max(1, min(default_threads(), cores // workers))


def configure_threads(n: int | None = None) -> int:
    """Set this process's torch threads to ``n`` (default: ``default_threads()``), the thread
    counts its child processes inherit, and OpenMP's wait policy (WAIT_POLICY, unless
    $OMP_WAIT_POLICY is set), which applies only if torch has not loaded yet (and in children).
    Returns the count set."""
    global _policy_in_effect
    n = default_threads() if n is None else _parse(n, "configure_threads: n")
    for var in _COUNT_VARS:
        os.environ[var] = str(n)
    if _policy_in_effect is None:
        loaded = "torch" in sys.modules
        os.environ.setdefault("OMP_WAIT_POLICY", WAIT_POLICY)  # children load torch afresh: it applies there
        _policy_in_effect = (_POLICY_FOUND or _OPENMP_DEFAULT) if loaded else os.environ["OMP_WAIT_POLICY"]
    import torch

    torch.set_num_threads(n)
    return n


def thread_settings() -> dict:
    """What this process runs with, for a run's config record: torch's threads (None before
    torch loads), OpenMP's wait policy, the cores it may use and $MOMA_THREADS."""
    torch = sys.modules.get("torch")
    policy = _policy_in_effect or (_POLICY_FOUND if torch is not None else os.environ.get("OMP_WAIT_POLICY")) or _OPENMP_DEFAULT
    return {
        "threads": torch.get_num_threads() if torch is not None else None,
        "wait_policy": policy.lower(),
        "cores": available_cores(),
        "moma_threads": os.environ.get(ENV_VAR),
    }
