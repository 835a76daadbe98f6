"""A variant outside moma (examples/onesided_advil.py): a subclass of a few lines, registered,
trained from ``moma train``, saved, loaded and resumed exactly; and the seams it uses."""

from __future__ import annotations

import importlib.util
import inspect
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

import moma
from moma.testing import check_learner

ROOT = Path(__file__).resolve().parents[1]
TINY = dict(steps=100, log_every=50, checkpoint_every=50, eval_episodes=1, progress=False, batch_size=32, hidden=(32, 32))


@pytest.fixture(scope="module")
def example():
    spec = importlib.util.spec_from_file_location("onesided_advil", ROOT / "examples" / "onesided_advil.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules["onesided_advil"] = module
    spec.loader.exec_module(module)
    yield module
    sys.modules.pop("onesided_advil", None)


@pytest.fixture
def registered(example):
    from moma.learners import unregister_learner

    moma.register_learner("advil-onesided", example.OneSidedAdVIL)
    yield example.OneSidedAdVIL
    unregister_learner("advil-onesided")


@pytest.fixture(scope="module")
def demos(pendulum_demos):
    return pendulum_demos


def test_the_one_sided_variant_is_a_few_lines(example):
    lines = [l for cls in (example.OneSidedStack, example.OneSidedAdVIL)
             for l in inspect.getsource(cls).splitlines() if l.strip()]
    assert len(lines) <= 15, "\n".join(lines)


def test_its_penalty_is_one_sided(example, demos):
    from moma.algorithms.advil import AdVILStack

    learner = example.OneSidedAdVIL("Pendulum-v1", demos=demos, config=moma.AdVIL.Config(**TINY), seed=0)
    core = learner.core
    points = torch.randn(1, 64, 4, generator=torch.Generator().manual_seed(0))
    norm = torch.sqrt((core.f.input_gradient(points) ** 2).sum(-1) + 1e-12).detach()  # (1, 64)
    above = float(norm.max()) + 0.5  # every norm below the target: nothing to pay, one-sided
    one, m = core.critic_penalty(points, above, 10.0)
    two, _ = AdVILStack.critic_penalty(core, points, above, 10.0)
    one, two = one.detach(), two.detach()
    assert one.shape == (1,) and float(one) == 0.0 and float(two) > 0 and float(m["gradient_penalty"]) == 0.0
    below = float(norm.min()) / 2  # every norm above it: the same as the two-sided penalty
    one, _ = core.critic_penalty(points, below, 10.0)
    two, _ = AdVILStack.critic_penalty(core, points, below, 10.0)
    assert torch.allclose(one, two) and torch.allclose(one, 10.0 * ((norm - below) ** 2).mean(-1))
    middle = float(norm.median())  # half pay: by hand, only the norms above the target count
    one, m = core.critic_penalty(points, middle, 2.0)
    assert torch.allclose(one, 2.0 * (torch.clamp(norm - middle, min=0) ** 2).mean(-1))
    assert torch.allclose(m["grad_norm"], norm.mean(-1))


def test_the_variant_trains_from_moma_train_saves_loads_and_resumes_exactly(registered, demos, tmp_path):
    import moma.cli
    from moma.logging import read_metrics

    torch.set_num_threads(1)
    moma.save_demos(demos, tmp_path / "demos.npz")
    options = ["--steps", "100", "--log-every", "50", "--checkpoint-every", "50", "--batch-size", "32", "--eval-episodes", "1",
               "--hidden", "32", "32"]
    code = moma.cli.main(["train", "advil-onesided", "--env", "Pendulum-v1", "--demos", str(tmp_path / "demos.npz"), *options,
                          "--out", str(tmp_path / "runs")])
    assert code == 0
    (run_dir,) = (tmp_path / "runs").glob("**/advil-onesided-Pendulum-v1-s0-*")
    assert (run_dir / "policy.zip").exists() and [r["step"] for r in read_metrics(run_dir) if "train/f_loss" in r] == [50, 100]
    # the same run in Python: its penalty is its own (AdVIL's critic differs), and it keeps the contract
    cfg = moma.AdVIL.Config(**TINY)
    variant = registered("Pendulum-v1", demos=demos, config=cfg, seed=0).learn(100)
    advil = moma.AdVIL("Pendulum-v1", demos=demos, config=cfg, seed=0).learn(100)
    assert not torch.equal(variant.core.f.weights[0], advil.core.f.weights[0])
    loaded = moma.load_learner(variant.save(tmp_path / "variant.zip"))
    assert type(loaded) is registered and loaded.step == 100
    report = check_learner(registered, "Pendulum-v1", demos=demos, config=cfg, workdir=tmp_path / "check")
    assert report == {"steps": 100, "points": 2, "checkpoint_every": 50}


def test_the_docs_show_the_example_as_it_is(example):
    page = (ROOT / "docs" / "extending.md").read_text()
    for cls in (example.OneSidedStack, example.OneSidedAdVIL):
        assert inspect.getsource(cls) in page, cls.__name__
