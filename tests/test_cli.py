"""The CLI end to end on tiny budgets, through moma.cli.main."""

import numpy as np
import pytest

from moma.cli import main
from moma.errors import ConfigError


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


# -- moma train's options: did you mean, choices, the same checks as from Python -----------------


def _usage_error(capsys, argv):
    with pytest.raises(SystemExit) as exit_info:
        main(argv)
    assert exit_info.value.code == 2
    return capsys.readouterr().err.splitlines()[-1]


@pytest.mark.parametrize("argv, hint", [
    (["train", "adril", "--env", "Pendulum-v1", "--demos", "d.npz", "--total-timesteps", "600"], "--total-timesteps: did you mean --steps?"),
    (["train", "bc", "--env", "Pendulum-v1", "--demos", "d.npz", "--learning-rate", "1e-3"], "--learning-rate: did you mean --lr?"),
    (["train", "advil", "--env", "Pendulum-v1", "--demos", "d.npz", "--lr-pi", "1e-3"], "--lr-pi: did you mean --lr?"),
    (["train", "sqil", "--env", "Pendulum-v1", "--demos", "d.npz", "--eval-freq=100"], "--eval-freq: did you mean --eval-every?"),
    (["train", "gail", "--env", "Pendulum-v1", "--demos", "d.npz", "--discrete-hidden", "8"], "--discrete-hidden: did you mean --hidden-discrete?"),
    (["train", "gail", "--env", "Pendulum-v1", "--demos", "d.npz", "--disc-learning-rate", "1e-3"], "--disc-learning-rate: did you mean --lr-f?"),
    (["train", "dagger", "--env", "CartPole-v1", "--steps", "5"], "--steps: did you mean --updates-per-round?"),
    (["train", "daequil", "--env", "CartPole-v1", "--pi-steps", "5"], "--pi-steps: did you mean --updates-per-round?"),
    (["train", "bc", "--env", "Pendulum-v1", "--demos", "d.npz", "--loss", "mse"], "--loss: did you mean --bc-loss?"),
    (["train", "bc", "--env", "Pendulum-v1", "--demos", "d.npz", "--n-trajs", "3"], "--n-trajs: did you mean --n-trajectories?"),
    (["train", "bc", "--env", "Pendulum-v1", "--demos", "d.npz", "--batchsize", "3"], "--batchsize: did you mean --batch-size?"),
    (["expert", "train", "CartPole-v1", "--total-timesteps", "5"], "--total-timesteps: did you mean --steps?"),
])
def test_an_unknown_option_gets_did_you_mean(capsys, argv, hint):
    line = _usage_error(capsys, argv)
    assert line.startswith(f"moma {' '.join(argv[:2]) if argv[0] == 'train' else 'expert train'}: error: unrecognized arguments: ")
    assert line.endswith(hint)


def test_an_unknown_option_with_no_likely_one_is_refused_as_before(capsys):
    line = _usage_error(capsys, ["train", "bc", "--env", "E", "--demos", "d.npz", "--zzzz", "1"])
    assert line == "moma train bc: error: unrecognized arguments: --zzzz 1"


def test_train_help_lists_the_string_choices(capsys):
    with pytest.raises(SystemExit):
        main(["train", "daequil", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "--bc-loss {auto,ce,mse,mse-pairwise}" in text and "one of: ftrl, bc" in text
    assert "--demo-labels {actions,headings}" in text


def test_the_cli_refuses_what_python_refuses_in_the_same_words(tmp_path, capsys):
    import moma

    with pytest.raises(ConfigError) as err:
        moma.BC.Config(lr=float("inf"))
    demos = tmp_path / "d.npz"
    for value in ("inf", "-inf", "nan"):
        assert main(["train", "bc", "--env", "Pendulum-v1", "--demos", str(demos), f"--lr={value}"]) == 1
        line = capsys.readouterr().err.splitlines()[0]
        assert line.startswith("moma: error: ConfigError: bc: lr: expected a")
    assert main(["train", "bc", "--env", "Pendulum-v1", "--demos", str(demos), "--lr", "inf"]) == 1
    assert capsys.readouterr().err.splitlines()[0] == f"moma: error: ConfigError: {err.value}"
    assert not (tmp_path / "runs").exists()


def test_bool_words_mean_the_same_everywhere():
    from moma.cli import build_parser

    parse = build_parser().parse_args
    args = parse(["train", "bc", "--env", "E", "--demos", "d.npz", "--normalize-obs", "no", "--n-trajectories", "2"])
    assert args.normalize_obs is False and args.n_trajectories == 2
    for bad in (["--n-trajectories", "0"], ["--seed", "-1"], ["--normalize-obs", "maybe"]):
        with pytest.raises(SystemExit):
            parse(["train", "bc", "--env", "E", "--demos", "d.npz", *bad])


def test_train_reads_minari_ids_as_inspect_does(tmp_path, capsys):
    out = tmp_path / "runs"
    assert main(["demos", "inspect", "minari:nope/none-v0"]) == 1
    inspect = capsys.readouterr().err.splitlines()[0]
    assert main(["train", "bc", "--env", "Pendulum-v1", "--demos", "minari:nope/none-v0", "--out", str(out)]) == 1
    train = capsys.readouterr().err.splitlines()[0]
    assert "no such demonstrations file" not in train
    reason = inspect.split("minari:nope/none-v0", 1)[1]
    assert reason and reason in train  # the same refusal, from the same reader


# -- once and lazily -------------------------------------------------------------------------------

_IMPORTS = """
import json, sys
{setup}
print(json.dumps(sorted(m for m in sys.modules if m == "torch" or m.startswith(("stable_baselines3", "moma.algorithms.")))))
"""


def _imported_by(setup: str) -> list[str]:
    import json
    import subprocess
    import sys

    out = subprocess.run([sys.executable, "-c", _IMPORTS.format(setup=setup)], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.splitlines()[-1])


def test_help_imports_no_command_module():
    setup = "from moma.cli import main\ntry:\n    main(['--help'])\nexcept SystemExit:\n    pass"
    assert _imported_by(setup) == []  # not even torch


def test_demos_inspect_imports_neither_sb3_nor_the_learners(tmp_path):
    from moma.data import save_demos
    from tests.algorithms.test_offline import pendulum_data

    path = tmp_path / "d.npz"
    save_demos(pendulum_data(n_trajectories=2).dataset, path)
    setup = f"from moma.cli import main\nassert main(['demos', 'inspect', {str(path)!r}]) == 0"
    assert [m for m in _imported_by(setup) if m != "torch"] == []


_WHOLE = """
import argparse
from moma.cli import build_parser

def fill(parser):  # every command's module, every learner's options
    parser.populate()
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for child in action.choices.values():
                fill(child)

parser = build_parser(lazy=False)
fill(parser)
"""


def _whole_parser_imports() -> list[str]:
    return _imported_by(_WHOLE)


def test_the_whole_parser_holds_every_learner():
    assert {f"moma.algorithms.{n}" for n in ("bc", "valuedice", "advil", "gail", "sqil", "adril", "dagger", "daequil")} <= set(
        _whole_parser_imports())


def test_train_of_one_learner_imports_that_learner_only():
    setup = ("from moma.cli import main\ntry:\n    main(['train', 'bc', '--env', 'E', '--demos', 'd.npz', '--steps', 'x'])\n"
             "except SystemExit:\n    pass")
    assert [m for m in _imported_by(setup) if m != "torch"] == ["moma.algorithms.bc", "moma.algorithms.offline"]


def test_the_whole_parser_imports_no_sb3():
    assert not [m for m in _whole_parser_imports() if m.startswith("stable_baselines3")]


def test_commands_list_what_their_modules_register():
    import argparse

    from moma.cli import COMMANDS, build_parser

    def commands(parser):
        action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
        return {c.dest: c.help for c in action._choices_actions}

    assert commands(build_parser()) == commands(build_parser(lazy=False))
    assert commands(build_parser()) == {k: v for table in COMMANDS.values() for k, v in table.items()}


def test_train_help_lines_are_the_learners_docstrings_read_without_importing_them():
    import importlib

    from moma.algorithms import LEARNERS
    from moma.experiments import train_cli

    for name, (module, _) in LEARNERS.items():
        from_source = train_cli._module_doc(module)
        assert from_source and from_source == (importlib.import_module(module).__doc__ or "").strip(), name
