"""The CLI end to end on tiny budgets, through moma.cli.main."""

import numpy as np
import pytest

from moma.cli import main


def test_help_lists_the_commands(capsys):
    assert main([]) == 0
    out = capsys.readouterr().out
    for command in ("envs", "expert", "demos", "demo"):
        assert command in out


def test_every_subcommand_has_help(capsys):
    for argv in (["envs"], ["expert", "train"], ["expert", "evaluate"], ["demos", "collect"], ["demos", "inspect"], ["demos", "convert"], ["demo"]):
        with pytest.raises(SystemExit) as exit_info:
            main([*argv, "--help"])
        assert exit_info.value.code == 0
        assert "usage: moma" in capsys.readouterr().out


def test_envs_lists_the_papers_environments(capsys):
    assert main(["envs"]) == 0
    out = capsys.readouterr().out
    assert "HalfCheetahBul" in out and "moma/Forest" in out


def test_collect_inspect_convert_round_trip(tmp_path, capsys, cartpole_expert_dir):
    out = tmp_path / "demos.npz"
    assert main(["demos", "collect", "--expert", str(cartpole_expert_dir), "--env", "CartPole-v1", "--n", "3", "--out", str(out)]) == 0
    assert "3 trajectories" in capsys.readouterr().out
    assert main(["demos", "inspect", str(out), "--env", "CartPole-v1"]) == 0
    text = capsys.readouterr().out
    assert "every trajectory fits CartPole-v1" in text and "length" in text
    assert main(["demos", "convert", str(out), "--out", str(tmp_path / "copy.npz")]) == 0
    from moma.data import load_demos

    a, b = load_demos(out), load_demos(tmp_path / "copy.npz")
    np.testing.assert_array_equal(a[0].obs, b[0].obs)


def test_paper_demos_need_the_trusted_flag(paper_dir, tmp_path, capsys):
    path = str(paper_dir / "CartPole-v1" / "demos.npz")
    assert main(["demos", "inspect", path]) == 1
    err = capsys.readouterr().err
    assert "moma: error: DataError" in err and "--trusted" in err and "Traceback" not in err
    assert main(["demos", "inspect", path, "--trusted"]) == 0
    assert main(["demos", "convert", path, "--trusted", "--out", str(tmp_path / "cp.npz")]) == 0
    assert main(["demos", "inspect", str(tmp_path / "cp.npz")]) == 0  # moma's format needs no trust


def test_errors_are_one_line_unless_debug(tmp_path, capsys):
    assert main(["demos", "inspect", str(tmp_path / "missing.npz")]) == 1
    err = capsys.readouterr().err
    assert err.startswith("moma: error: DataError:") and "no such file" in err and "Traceback" not in err
    assert main(["--debug", "demos", "inspect", str(tmp_path / "missing.npz")]) == 1
    assert "Traceback" in capsys.readouterr().err


def test_expert_evaluate_and_convert(paper_dir, tmp_path, capsys):
    assert main(["expert", "evaluate", "paper", "--env", "CartPole-v1", "--episodes", "2"]) == 0
    assert "J = 500.0" in capsys.readouterr().out
    assert main(["expert", "evaluate", "paper", "--env", "moma/LunarLanderTruncated-v3", "--episodes", "2"]) == 0
    capsys.readouterr()
    out = tmp_path / "pendulum.zip"
    assert main(["expert", "convert", "paper", "--env", "Pendulum-v1", "--out", str(out)]) == 0
    assert main(["expert", "evaluate", str(out), "--env", "Pendulum-v1", "--episodes", "2"]) == 0


def test_expert_train_tiny(tmp_path, capsys):
    out = tmp_path / "expert"
    argv = ["expert", "train", "CartPole-v1", "--steps", "1024", "--out", str(out), "--no-progress", "--checkpoint-every", "512"]
    assert main(argv) == 0
    assert (out / "expert.zip").exists() and (out / "expert.json").exists()
    assert "saved" in capsys.readouterr().out


def test_demo_end_to_end(tmp_path, capsys, cartpole_expert_dir):
    out = tmp_path / "demo"
    assert main(["demo", "--out", str(out), "--expert-dir", str(cartpole_expert_dir), "--sections", "forest"]) == 0
    text = (out / "report.md").read_text()
    assert "## 3. Evaluation" in text and "| expert |" in text and "Forest navigation" in text
    for png in ("evaluation.png", "forest.png"):
        assert (out / png).stat().st_size > 1000
    assert "report at" in capsys.readouterr().out
    assert main(["demo", "--sections", "nonsense", "--out", str(out)]) == 1
