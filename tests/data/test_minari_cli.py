"""A local Minari dataset is read alike by ``moma demos inspect`` and ``moma train --demos``."""

import numpy as np
import pytest


@pytest.mark.slow  # about 20 s: moma train runs a run
def test_inspect_and_train_both_accept_a_local_minari_dataset(tmp_path, monkeypatch, capsys):
    pytest.importorskip("minari")
    pytest.importorskip("h5py")
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "minari"))
    from moma.cli import main
    from moma.data import Dataset, Trajectory
    from moma.data.minari_io import export_minari

    rng = np.random.default_rng(0)
    trajs = [Trajectory(obs=rng.normal(size=(9, 3)).astype(np.float32), acts=rng.uniform(-2, 2, (8, 1)), rewards=np.zeros(8),
                        truncated=True, meta={"seed": i}) for i in range(2)]
    export_minari(Dataset(trajs, env_id="Pendulum-v1"), "moma/cli-v0", "Pendulum-v1")
    assert main(["demos", "inspect", "minari:moma/cli-v0"]) == 0
    assert "16 steps" in capsys.readouterr().out
    out = tmp_path / "run"
    assert main(["train", "bc", "--env", "Pendulum-v1", "--demos", "minari:moma/cli-v0", "--steps", "2", "--log-every", "1",
                 "--eval-episodes", "1", "--out", str(out)]) == 0, capsys.readouterr().err
    assert list(out.rglob("record.json"))
