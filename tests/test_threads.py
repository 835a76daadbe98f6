"""moma.threads: the thread default, its override and the counts given to workers (issue 19).
No timing here: benchmarks/threads.py measures what the default is chosen from."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st

from moma import threads
from moma.errors import ConfigError


@pytest.fixture
def clean_env(monkeypatch):
    """No thread variable from the shell; whatever configure_threads sets is undone afterwards."""
    for var in (threads.ENV_VAR, "OMP_NUM_THREADS", "MKL_NUM_THREADS", "OMP_WAIT_POLICY"):
        monkeypatch.delenv(var, raising=False)
    monkeypatch.setattr(threads, "_policy_in_effect", None)
    before = torch.get_num_threads()
    yield monkeypatch
    torch.set_num_threads(before)


def cores(monkeypatch, n: int) -> None:
    monkeypatch.setattr(threads, "available_cores", lambda: n)


@given(workers=st.integers(1, 64), n_cores=st.integers(1, 64), override=st.sampled_from([None, "1", "2", "3", "64"]))
def test_workers_never_run_more_threads_than_cores(workers, n_cores, override):
    old = os.environ.pop(threads.ENV_VAR, None)
    try:
        if override is not None:
            os.environ[threads.ENV_VAR] = override
        t = threads.threads_per_worker(workers, cores=n_cores)
    finally:
        os.environ.pop(threads.ENV_VAR, None)
        if old is not None:
            os.environ[threads.ENV_VAR] = old
    assert t >= 1
    if workers <= n_cores:
        assert workers * t <= n_cores
    else:
        assert t == 1  # more workers than cores: one thread each, the OS shares the cores


def test_the_default_is_one_thread_and_the_override_is_honoured(clean_env):
    cores(clean_env, 4)
    assert threads.default_threads() == threads.DEFAULT_THREADS == 1
    assert threads.threads_per_worker(1) == 1  # the default, not cores // workers
    clean_env.setenv(threads.ENV_VAR, "3")
    assert threads.default_threads() == 3
    assert threads.threads_per_worker(1) == 3
    assert threads.threads_per_worker(2) == 2  # 2 workers x 3 threads would oversubscribe 4 cores
    assert threads.threads_per_worker(8) == 1
    clean_env.setenv(threads.ENV_VAR, "16")
    assert threads.default_threads() == 4  # never more than the cores


@pytest.mark.parametrize("value", ["0", "-1", "two", "1.5"])
def test_a_bad_override_names_the_variable(clean_env, value):
    clean_env.setenv(threads.ENV_VAR, value)
    with pytest.raises(ConfigError, match="MOMA_THREADS"):
        threads.default_threads()


def test_bad_worker_counts_are_errors():
    with pytest.raises(ConfigError, match="workers"):
        threads.threads_per_worker(0)
    with pytest.raises(ConfigError, match="cores"):
        threads.threads_per_worker(1, cores=0)


def test_configure_threads_sets_torch_and_what_children_inherit(clean_env):
    cores(clean_env, 2)
    assert threads.configure_threads(2) == 2
    assert torch.get_num_threads() == 2
    assert os.environ["OMP_NUM_THREADS"] == os.environ["MKL_NUM_THREADS"] == "2"
    assert threads.configure_threads() == 1 and torch.get_num_threads() == 1
    clean_env.setenv(threads.ENV_VAR, "2")
    assert threads.configure_threads() == 2 and torch.get_num_threads() == 2
    with pytest.raises(ConfigError):
        threads.configure_threads(0)


def test_thread_settings_record_what_the_process_runs_with(clean_env):
    threads.configure_threads(1)
    settings = threads.thread_settings()
    assert settings["threads"] == torch.get_num_threads() == 1
    assert settings["cores"] == threads.available_cores()
    assert settings["moma_threads"] is None
    json.dumps(settings)  # fits a run's config record
    # torch loaded before configure_threads here: OpenMP kept the policy it started with
    assert settings["wait_policy"] == "default"
    assert os.environ["OMP_WAIT_POLICY"] == threads.WAIT_POLICY  # for child processes


def _fresh(code: str) -> dict:
    env = {k: v for k, v in os.environ.items() if k not in (threads.ENV_VAR, "OMP_WAIT_POLICY", "OMP_NUM_THREADS")}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_the_wait_policy_applies_when_moma_configures_before_torch_loads():
    first = _fresh("import json; from moma.threads import configure_threads, thread_settings; configure_threads(); "
                   "print(json.dumps(thread_settings()))")
    assert first["wait_policy"] == "passive" and first["threads"] == 1
    late = _fresh("import json, torch; from moma.threads import configure_threads, thread_settings; configure_threads(); "
                  "print(json.dumps(thread_settings()))")
    assert late["wait_policy"] == "default"
