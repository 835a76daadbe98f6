"""The interactive pieces: the expert protocol, rounds, the aggregate and its cap, the round loop."""

from tests.algorithms.rounds import run_rounds
import numpy as np
import pytest
import torch

from moma.algorithms import dagger
from moma.algorithms.interactive import (
    Aggregate,
    ExpertLabeler,
    InteractiveExpert,
    RoundData,
    as_interactive_expert,
    collect_round,
    label_first_round,
)
from moma.envs.forest import ForestDemonstrator
from moma.errors import ConfigError

FOREST = "moma/Forest-v0"
LANDER = "moma/LunarLanderTruncated-v3"


def cartpole_expert(obs):
    """A scripted CartPole controller (500 on every seed): push towards where the pole falls."""
    return (obs[:, 2] + 0.5 * obs[:, 3] + 0.1 * obs[:, 1] > 0).astype(np.int64)


def _round(r, n, value=0.0):
    return RoundData(obs=np.full((n, 2), value, np.float32), full_obs=None, learner_actions=np.zeros(n),
                     expert_actions=np.arange(n, dtype=np.float64), round=r, returns=np.zeros(1))


def test_adapters_fit_the_protocol():
    labeler = as_interactive_expert(cartpole_expert, "CartPole-v1")
    assert isinstance(labeler, InteractiveExpert) and labeler.reads is None
    obs = np.array([[0.0, 0.0, 0.1, 0.0], [0.0, 0.0, -0.1, 0.0]])
    assert labeler.label(obs).tolist() == [1, 0]
    forest = as_interactive_expert(ForestDemonstrator(seed=0), FOREST)
    a1 = forest.label(np.array([[50.0, 0.0, np.pi / 2, 0.0]] * 3), np.random.default_rng(0))
    assert a1.shape == (3, 1)
    with pytest.raises(ConfigError, match="cannot ask"):
        ExpertLabeler(object())


def test_the_paper_lander_expert_reads_the_full_state(paper_dir):
    from moma.experts import load_expert

    labeler = as_interactive_expert(load_expert("paper", LANDER), LANDER)
    assert labeler.reads == "full_obs"
    data = collect_round(None, labeler, LANDER, 2, round_index=0, seed=0, beta=1.0)
    assert data.obs.shape[1] == 6 and data.full_obs.shape[1] == 8
    np.testing.assert_array_equal(data.full_obs[:, :6], data.obs)
    # the paper's expert is deterministic: relabelling its own states gives its executed actions
    np.testing.assert_array_equal(labeler.label(data.full_obs), data.expert_actions)
    assert data.returns.mean() > 200


def test_collect_round_records_states_learner_actions_and_labels():
    expert = as_interactive_expert(cartpole_expert, "CartPole-v1")
    always_left = lambda obs: np.zeros(len(obs), dtype=np.int64)  # noqa: E731
    data = collect_round(always_left, expert, "CartPole-v1", 3, round_index=1, seed=5, beta=0.0)
    assert len(data) == len(data.learner_actions) == len(data.expert_actions)
    assert (data.learner_actions == 0).all()  # the learner's own actions, as executed
    np.testing.assert_array_equal(data.expert_actions, cartpole_expert(data.obs))  # the expert's labels
    assert data.returns.max() < 20  # pushing left drops the pole fast: these are the learner's states
    mixed = collect_round(always_left, expert, "CartPole-v1", 3, round_index=1, seed=5, beta=0.7,
                          rng=np.random.default_rng(0))
    assert mixed.returns.mean() > data.returns.mean()  # the expert's share keeps the pole up longer
    with pytest.raises(ConfigError, match="needs a learner"):
        collect_round(None, expert, "CartPole-v1", 1, round_index=1, seed=0, beta=0.5)


def test_heading_labels_are_the_authors_demonstration_labels():
    expert = as_interactive_expert(ForestDemonstrator(seed=0), FOREST)
    data = collect_round(None, expert, FOREST, 2, round_index=0, seed=0, beta=1.0, rng=np.random.default_rng(0))
    executed = data.expert_actions.copy()
    # the start (50, 0, pi/2) has a tree dead ahead on the default layout: the demonstrator swerves there
    assert abs(executed[0, 0] - np.pi / 2) > np.pi / 4
    relabelled = label_first_round(data, "headings", FOREST)
    np.testing.assert_allclose(relabelled.expert_actions[:, 0], data.obs[:, 2])
    assert relabelled.expert_actions[0, 0] == pytest.approx(np.pi / 2)  # "keep the heading", in front of the tree
    kept = collect_round(None, expert, FOREST, 1, round_index=0, seed=0, beta=1.0, rng=np.random.default_rng(0))
    labels = kept.expert_actions.copy()
    # within an episode, every state's heading is the action executed one step before it
    np.testing.assert_allclose(kept.obs[1:, 2], labels[:-1, 0], atol=1e-6)
    np.testing.assert_array_equal(label_first_round(kept, "actions", FOREST).expert_actions, labels)
    with pytest.raises(ConfigError, match="forest's"):
        label_first_round(kept, "headings", "CartPole-v1")
    with pytest.raises(ConfigError, match="demo_labels must be"):
        dagger.Config(demo_labels="previous")


def test_aggregate_keeps_every_round_and_caps_the_oldest_first():
    agg = Aggregate()
    for r in range(4):
        agg.add(_round(r, 10, value=r))
    assert agg.round_ids == [0, 1, 2, 3] and agg.n_samples == 40
    assert agg.concatenated()["round"].tolist() == [r for r in range(4) for _ in range(10)]
    capped = Aggregate(max_samples=25)
    for r in range(4):
        capped.add(_round(r, 10, value=r))
    # round 0 (the expert's demonstrations) is kept whole; round 1 went, then half of round 2
    assert capped.n_samples == 25 and capped.round_ids == [0, 2, 3]
    assert len(capped.get(2)) == 5 and capped.get(2).expert_actions.tolist() == [5, 6, 7, 8, 9]
    restored = Aggregate.from_state_dict(capped.state_dict())
    assert restored.round_ids == capped.round_ids and restored.n_samples == 25
    with pytest.raises(ValueError, match="added after"):
        agg.add(_round(2, 3))


def test_rounds_resume_from_a_checkpoint_exactly(tmp_path):
    """Stopping after round 1 and resuming gives the numbers of an uninterrupted run."""
    from moma.experiments import InProcessExecutor, RunSpec, run_sweep

    over = {"rounds": 3, "updates_per_round": 60, "eval_episodes": 1, "trajs_per_round": 1}
    full = run_rounds(dagger.DAgger, FOREST, dagger.DAgger.config_for(FOREST, **over), seed=3, progress=False, log=None)

    class Stop(Exception):
        pass

    spec = RunSpec("dagger", FOREST, seed=3, overrides=over)
    original = dagger.DAggerCore.update

    def update_then_stop(self, aggregate, round_index):
        if round_index == 2:
            raise Stop("interrupted")
        return original(self, aggregate, round_index)

    dagger.DAggerCore.update = update_then_stop
    try:
        first = run_sweep([spec], tmp_path, InProcessExecutor(threads_per_run=1), progress=False, print_plan=False)
    finally:
        dagger.DAggerCore.update = original
    assert first.failed
    second = run_sweep([spec], tmp_path, InProcessExecutor(threads_per_run=1), progress=False, print_plan=False)
    assert not second.failed
    import json

    evals = [json.loads(line) for line in (tmp_path / "runs" / spec.run_id / "evals.jsonl").read_text().splitlines()]
    assert [e["step"] for e in evals] == [0, 1, 2]
    assert [e["mean"] for e in evals] == pytest.approx([e["mean"] for e in full.evals])
    from moma.policies import load_policy

    policy = load_policy(tmp_path / "runs" / spec.run_id / "policy.zip")
    obs = full.aggregate.concatenated()["obs"]
    np.testing.assert_allclose(policy.act(obs), full.policy.act(obs), atol=1e-5)


def test_cli_trains_and_reports(tmp_path, capsys):
    from moma.cli import main

    assert main(["train", "dagger", "--env", FOREST, "--rounds", "2", "--updates-per-round", "100", "--trajs-per-round", "2",
                 "--eval-episodes", "1", "--seed", "1", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "rounds" in out and "policy.zip" in out
    assert list(tmp_path.glob("runs/*/policy.zip"))
    assert main(["train", "daequil", "--env", FOREST, "--rounds", "1", "--updates-per-round", "10", "--f-updates-per-round", "10",
                 "--forest-crash", "nope", "--trajs-per-round", "1", "--eval-episodes", "1", "--out", str(tmp_path)]) == 1
    err = capsys.readouterr().err
    assert "forest_crash" in err and len(err.strip().splitlines()) == 2  # the error and the --debug hint
    assert len([p for p in tmp_path.glob("runs/*") if not p.name.startswith(".")]) == 1  # nothing started for the refused run


def test_forest_figure_runs_through_the_runner_report_and_figure4(tmp_path):
    """The forest figure's trainers, the report's round axis and the Figure 4 picture, end to end."""
    from moma.experiments.forest_figures import forest_figure_from_store
    from moma.experiments import InProcessExecutor, RunSpec, build_report, get_figure, run_sweep

    tiny = {"dagger": {"rounds": 2, "updates_per_round": 30, "trajs_per_round": 1, "eval_episodes": 1},
            "daequil": {"rounds": 2, "updates_per_round": 10, "f_updates_per_round": 10, "trajs_per_round": 1, "eval_episodes": 1,
                        "first_round_updates": 10}}
    specs = [RunSpec(s.algorithm, s.env, seed=s.seed, overrides=tiny[s.algorithm])
             for s in get_figure("forest").runs("quick") if s.seed == 0]
    summary = run_sweep(specs, tmp_path, InProcessExecutor(threads_per_run=1), figure=get_figure("forest"),
                        scale="quick", progress=False, print_plan=False)
    assert not summary.failed
    for spec in specs:
        assert (tmp_path / "runs" / spec.run_id / "forest.png").stat().st_size > 0
    report = build_report(tmp_path)
    assert report.exists()
    picture = forest_figure_from_store(tmp_path)
    assert picture.name == "forest-figure4.png" and picture.stat().st_size > 10_000
