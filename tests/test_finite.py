"""Training stops at the first point whose loss or weights are not finite, naming the step and
the quantity, and keeps no checkpoint of the broken state."""

import math

import numpy as np
import pytest
import torch

from moma.training.finite import Diverged, check_finite


def _demos(n=4, T=50):
    from moma.data import Dataset, Trajectory

    rng = np.random.default_rng(0)
    return Dataset([Trajectory(obs=rng.normal(size=(T + 1, 3)).astype(np.float32), acts=rng.uniform(-2, 2, (T, 1)), truncated=True)
                    for _ in range(n)], env_id="Pendulum-v1")


def test_check_finite_names_the_quantity_and_the_place():
    check_finite("bc", "at update 5", {"loss": 1.0, "mse": np.array([0.5, 2.0])}, [("pi.weights[0]", torch.ones(3))])
    with pytest.raises(Diverged, match=r"^bc: loss is NaN at update 5; training stopped there"):
        check_finite("bc", "at update 5", {"mse": 1.0, "loss": math.nan})
    with pytest.raises(Diverged, match=r"^advil: f_loss is -inf \(network 1\) at update 5;"):
        check_finite("advil", "at update 5", {"f_loss": np.array([0.0, -math.inf, math.nan])})
    with pytest.raises(Diverged, match=r"^dagger: parameter net.0.weight holds 2 non-finite values of 6 in round 3; .*lower the learning rate"):
        check_finite("dagger", "in round 3", {"loss": 0.1}, [("net.0.bias", torch.zeros(2)), ("net.0.weight", torch.tensor([[1, math.inf, 0], [0, 0, math.nan]]))])


def test_bc_with_an_explosive_learning_rate_stops_at_the_first_chunk(tmp_path):
    """lr=1e30 is finite (the Config accepts it); after one chunk of 10 updates the loss is NaN."""
    import moma
    from moma.algorithms.bc import BC

    learner = BC("Pendulum-v1", demos=_demos(), config=BC.Config(steps=100, log_every=10, lr=1e30, progress=False, checkpoint_every=10), seed=0)
    with pytest.raises(Diverged, match=r"^bc: loss is NaN in the 10 updates up to update 10; training stopped there, before any checkpoint"):
        moma.train(learner, 100, tmp_path / "run")
    assert learner.step == 10 and not (tmp_path / "run" / "checkpoint.pt").exists()  # no checkpoint of the NaNs


def test_a_poisoned_weight_is_named_then_stops_the_next_chunk():
    """One weight made inf between chunks: the check names it (1 value of its tensor), and the
    next chunk stops on its NaN loss."""
    from moma.algorithms.bc import BC

    learner = BC("Pendulum-v1", demos=_demos(), config=BC.Config(steps=40, log_every=10, progress=False), seed=0).learn(10)
    with torch.no_grad():
        learner.core.pi.weights[1][0, 0, 0] = math.inf
    size = learner.core.pi.weights[1].numel()
    with pytest.raises(Diverged, match=rf"^bc: parameter pi.weights\[1\] holds 1 non-finite value of {size} at update 10"):
        check_finite("bc", "at update 10", {"loss": 0.5}, learner.core.named_parameters())
    with pytest.raises(Diverged, match=r"^bc: (loss|mse) is NaN in the 10 updates up to update 20"):
        learner.learn(10)


def test_stacked_training_stops_alike():
    from moma.algorithms.bc import BC
    from moma.algorithms.offline import prepare_data

    data = prepare_data(_demos(), "Pendulum-v1")
    cfg = BC.Config(steps=30, log_every=10, lr=1e30, progress=False)
    with pytest.raises(Diverged, match=r"^bc: loss is NaN \(network 0\) in the 10 updates up to update 10"):
        BC.train_stacked(cfg, data, seeds=(0, 1))


def test_dagger_stops_in_the_round_that_diverged():
    from moma.algorithms import dagger

    cfg = dagger.DAgger.config_for("moma/Forest-v0", rounds=2, updates_per_round=20, trajs_per_round=1, eval_episodes=1, lr=1e30)
    learner = dagger.DAgger("moma/Forest-v0", config=cfg, seed=0)
    with pytest.raises(Diverged, match=r"^dagger: (\w+ is NaN|parameter \S+ holds \d+ non-finite values? of \d+) in round 0; training stopped there"):
        learner.learn(2)


@pytest.mark.slow  # about 20 s: moma train runs a run
def test_moma_train_records_the_divergence_in_the_run(tmp_path, capsys):
    import json

    from moma.cli import main
    from moma.data import save_demos

    save_demos(_demos(), tmp_path / "d.npz")
    assert main(["train", "bc", "--env", "Pendulum-v1", "--demos", str(tmp_path / "d.npz"), "--lr", "1e30", "--steps", "50",
                 "--log-every", "10", "--out", str(tmp_path / "out")]) == 1
    assert "Diverged: bc: loss is NaN in the 10 updates up to update 10" in capsys.readouterr().err
    (status,) = (tmp_path / "out").rglob("status.json")
    recorded = json.loads(status.read_text())
    assert recorded["state"] == "failed" and recorded["error"].startswith("Diverged: bc: loss is NaN in the 10 updates up to update 10")
    assert not list((tmp_path / "out").rglob("checkpoint.pt"))
