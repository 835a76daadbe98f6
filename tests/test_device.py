"""device="auto" | "cpu" | "cuda": SB3's meaning of auto, one clear line where CUDA is missing.

The suite runs on the CPU; where this torch sees no CUDA device, asking for one must fail in one
line, for learners, the stacked offline cores and expert training and loading alike."""

from __future__ import annotations

import numpy as np
import pytest
import torch

import moma
from moma.errors import ConfigError
from moma.nets import StackedMLP, generator, place, resolve_device

no_cuda = pytest.mark.skipif(torch.cuda.is_available(), reason="checks the refusal where CUDA is missing")


def test_auto_means_cuda_when_available_else_cpu(monkeypatch):
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    assert resolve_device("auto") == torch.device("cpu")
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    assert resolve_device("auto") == torch.device("cuda")
    assert resolve_device("auto", types=("cpu",)) == torch.device("cpu")  # a learner that runs on the CPU only
    assert resolve_device("cpu") == resolve_device(torch.device("cpu")) == torch.device("cpu")


@pytest.mark.parametrize("bad", ["gpu", "", 0, None, "cuda:x"])
def test_other_devices_are_refused_in_one_line(bad, monkeypatch):
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    with pytest.raises(ConfigError, match="device") as err:
        resolve_device(bad, "bc")
    assert "\n" not in str(err.value)


@no_cuda
def test_cuda_without_cuda_is_one_clear_line_for_learners_and_cores(tmp_path):
    demos = moma.collect_demos(lambda o: (o[:, 2] > 0).astype(np.int64), "CartPole-v1", n_trajectories=2, seed=0)
    for make in (lambda: moma.BC("CartPole-v1", demos=demos, device="cuda"),
                 lambda: moma.AdVIL("CartPole-v1", demos=demos, device="cuda"),
                 lambda: moma.SQIL("CartPole-v1", demos=demos, device="cuda"),
                 lambda: moma.BC.train_stacked(moma.BC.Config(steps=1), None, device="cuda")):
        with pytest.raises(ConfigError, match=r"device 'cuda' asked for, but torch .* sees no CUDA device; use device='cpu'") as err:
            make()
        assert "\n" not in str(err.value)
    with pytest.raises(ConfigError, match="runs on the CPU only"):
        moma.DAgger("CartPole-v1", expert=lambda o: (o[:, 2] > 0).astype(np.int64), device="cuda")


@no_cuda
def test_cuda_without_cuda_is_one_clear_line_for_experts(tmp_path, capsys):
    from moma.cli import main
    from moma.experts import load_expert
    from moma.experts.train import train_expert

    with pytest.raises(ConfigError, match="expert training: device 'cuda' asked for"):
        train_expert("CartPole-v1", tmp_path / "e", device="cuda")
    assert not (tmp_path / "e").exists()  # refused before any work
    with pytest.raises(ConfigError, match="expert loading: device 'cuda' asked for"):
        load_expert("forest", "moma/Forest-v0", device="cuda")
    code = main(["expert", "train", "CartPole-v1", "--out", str(tmp_path / "e"), "--device", "cuda", "--steps", "64"])
    err = capsys.readouterr().err
    assert code != 0 and "device 'cuda' asked for" in err and "Traceback" not in err


def test_learners_on_auto_and_cpu_make_the_same_updates_here():
    """On this machine's device "auto" is whatever torch finds; on the CPU it changes nothing."""
    demos = moma.collect_demos(lambda o: (o[:, 2] > 0).astype(np.int64), "CartPole-v1", n_trajectories=2, seed=0)
    cfg = moma.BC.Config(steps=30, log_every=10, progress=False)
    a = moma.BC("CartPole-v1", demos=demos, config=cfg, seed=0).learn(30)
    b = moma.BC("CartPole-v1", demos=demos, config=cfg, seed=0, device="cpu").learn(30)
    assert a.device == torch.device("cpu")
    for p, q in zip(a.core.pi.parameters(), b.core.pi.parameters()):
        assert torch.equal(p, q)


def test_place_moves_nothing_on_the_cpu_and_keeps_the_optimisers_tensors():
    class Core:
        def __init__(self):
            self.pi = StackedMLP((3, 4, 1), [generator(0)])
            self.params = self.pi.parameters()
            self.opt = torch.optim.Adam(self.params)
            self.table = torch.zeros(2)

    core = Core()
    weights = list(core.pi.weights)
    assert place(core, torch.device("cpu")) is core and core.pi.weights == weights
    # elsewhere every tensor moves once, stays a trainable leaf, and the optimiser follows it
    moved = place(Core(), torch.device("meta"))
    assert moved.table.device.type == "meta" and all(p.device.type == "meta" and p.is_leaf and p.requires_grad
                                                     for p in moved.params)
    assert all(a is b for a, b in zip(moved.opt.param_groups[0]["params"], moved.pi.parameters()))
    assert all(a is b for a, b in zip(moved.params, moved.pi.parameters()))


@pytest.mark.parametrize("name", ["BC", "ValueDICE", "AdVIL", "GAIL", "SQIL", "AdRIL", "DAgger", "DAeQuIL"])
def test_every_learner_takes_a_device_and_load_passes_it_on(name):
    import inspect

    cls = getattr(moma, name)
    assert inspect.signature(cls).parameters["device"].default == "cpu"
    assert inspect.signature(cls.load).parameters["device"].default == "cpu"
    with pytest.raises(ConfigError, match="device must be one of auto, cpu, cuda"):
        cls("CartPole-v1", demos="unused.npz", expert="unused", device="tpu")


@no_cuda
def test_moma_train_with_cuda_without_cuda_is_one_line_before_any_work(tmp_path, capsys):
    from moma.cli import main

    demos = tmp_path / "demos.npz"
    moma.save_demos(moma.collect_demos(lambda o: (o[:, 2] > 0).astype(np.int64), "CartPole-v1", n_trajectories=2, seed=0), demos)
    code = main(["train", "bc", "--env", "CartPole-v1", "--demos", str(demos), "--out", str(tmp_path / "runs"),
                 "--device", "cuda", "--steps", "10"])
    err = capsys.readouterr().err
    assert code != 0 and "device 'cuda' asked for" in err and "Traceback" not in err
    assert not (tmp_path / "runs").exists()  # refused before the store was made


def test_moma_train_passes_its_device_to_the_learner(tmp_path, monkeypatch):
    from moma.cli import main
    from moma.experiments import trainers

    seen, build = [], trainers.build_learner

    def spy(spec, ctx=None):
        learner = build(spec, ctx)
        seen.append(learner.device)
        return learner

    monkeypatch.setattr(trainers, "build_learner", spy)
    demos = tmp_path / "demos.npz"
    moma.save_demos(moma.collect_demos(lambda o: (o[:, 2] > 0).astype(np.int64), "CartPole-v1", n_trajectories=2, seed=0), demos)
    assert main(["train", "bc", "--env", "CartPole-v1", "--demos", str(demos), "--out", str(tmp_path / "runs"),
                 "--device", "auto", "--steps", "10", "--eval-episodes", "1"]) == 0
    assert seen and str(seen[0]) == ("cuda" if torch.cuda.is_available() else "cpu")
