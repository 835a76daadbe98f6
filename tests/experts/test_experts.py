import json

import numpy as np
import pytest

from moma.errors import ConfigError, DataError
from moma.evaluation import evaluate
from moma.experts import CallableExpert, Expert, collect_demos, load_expert
from moma.experts.train import latest_checkpoint, train_expert


def test_callable_expert_fits_the_protocol():
    import gymnasium as gym

    e = CallableExpert(lambda obs: np.zeros(len(obs), dtype=np.int64), gym.spaces.Box(-1, 1, (4,)), gym.spaces.Discrete(2))
    assert isinstance(e, Expert)
    assert e.act(np.zeros(4)).shape == () and e.act(np.zeros((3, 4))).shape == (3,)


@pytest.mark.parametrize(
    "env_id,reference,tolerance,episodes",
    [
        ("CartPole-v1", 500.0, 0.0, 10),
        ("LunarLander-v3", 282.0, 0.10, 20),  # issue 2: within 10% of 282
        ("HalfCheetahBulletEnv-v0", 2154.0, 0.02, 10),  # issue 2: within 2% of 2154
    ],
)
def test_paper_experts_reproduce_their_returns(paper_dir, env_id, reference, tolerance, episodes):
    expert = load_expert("paper", env_id)
    result = evaluate(expert, env_id, n_episodes=episodes)
    assert abs(result.mean - reference) <= tolerance * abs(reference) + 1e-9, str(result)


@pytest.mark.slow
def test_paper_ant_expert_reproduces_its_return(paper_dir):
    # issue 2: within 3% of 2585. The expert has rare bad episodes (one in ~20 scores below 1000),
    # so this needs many episodes to say anything; see the closing note for measured numbers.
    result = evaluate(load_expert("paper", "AntBulletEnv-v0"), "AntBulletEnv-v0", n_episodes=50)
    assert abs(result.mean - 2585.0) <= 0.03 * 2585.0, str(result)


def test_paper_expert_on_the_truncated_lander_reads_the_full_state(paper_dir):
    expert = load_expert("paper", "moma/LunarLanderTruncated-v3")
    assert expert.observation_space.shape == (8,)
    demos = collect_demos(expert, "moma/LunarLanderTruncated-v3", 3, seed=0)
    assert demos.obs_shape == (6,)  # the learner's view is stored
    assert demos.returns.mean() > 200


def test_paper_expert_shape_check(paper_dir):
    from moma.experts.paper import load_paper_expert

    with pytest.raises(DataError, match="reads observations of size 26, CartPole-v1 gives"):
        load_paper_expert(paper_dir / "HalfCheetahBulletEnv-v0" / "halfcheetah_expert.zip", "CartPole-v1")


def test_paper_expert_converts_to_a_moma_policy(paper_dir, tmp_path):
    from moma.policies import load_policy

    expert = load_expert("paper", "Pendulum-v1")
    expert.save(tmp_path / "pendulum.zip")
    again = load_policy(tmp_path / "pendulum.zip")
    obs = np.random.default_rng(0).normal(size=(4, 3)).astype(np.float32)
    np.testing.assert_allclose(expert.act(obs), again.act(obs))


def test_load_expert_errors(tmp_path):
    with pytest.raises(DataError, match="no such expert file"):
        load_expert(tmp_path / "nothing.zip", "CartPole-v1")
    (tmp_path / "bad.zip").write_bytes(b"x")
    with pytest.raises(DataError, match="not a zip file"):
        load_expert(tmp_path / "bad.zip")
    with pytest.raises(ConfigError, match="needs an environment"):
        load_expert("paper")


def test_training_checkpoints_and_resumes(cartpole_expert_dir, tmp_path):
    meta = json.loads((cartpole_expert_dir / "expert.json").read_text())
    assert meta["algo"] == "PPO" and meta["total_timesteps"] == 2048 and meta["evaluation"]["n"] == 2
    found = latest_checkpoint(cartpole_expert_dir)
    assert found is not None and found[1] >= 1024
    # resume: a longer budget continues from the newest checkpoint rather than starting over
    import shutil

    out = tmp_path / "resumed"
    shutil.copytree(cartpole_expert_dir, out)
    expert = train_expert("CartPole-v1", out, total_timesteps=3072, progress_bar=False, eval_episodes=0, checkpoint_every=1024)
    assert expert.model.num_timesteps >= 3072
    assert latest_checkpoint(out)[1] >= 3072
    loaded = load_expert(out, "CartPole-v1")
    obs = np.zeros((2, 4), dtype=np.float32)
    np.testing.assert_array_equal(loaded.act(obs), expert.act(obs))


def test_demos_are_reproducible_from_a_seed(cartpole_expert_dir):
    expert = load_expert(cartpole_expert_dir, "CartPole-v1")
    a = collect_demos(expert, "CartPole-v1", 3, seed=5)
    b = collect_demos(expert, "CartPole-v1", 3, seed=5)
    assert [t.meta["seed"] for t in a] == [5, 6, 7]
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x.obs, y.obs)
        np.testing.assert_array_equal(x.acts, y.acts)
    assert a.meta["mean_return"] == pytest.approx(a.returns.mean())


def test_stochastic_forest_demos_follow_the_rng():
    from moma.envs.forest import ForestDemonstrator

    a = collect_demos(ForestDemonstrator(seed=1), "moma/Forest-v0", 5, seed=0)
    b = collect_demos(ForestDemonstrator(seed=1), "moma/Forest-v0", 5, seed=0)
    c = collect_demos(ForestDemonstrator(seed=2), "moma/Forest-v0", 5, seed=0)
    np.testing.assert_array_equal(a.returns, b.returns)
    assert any(not np.array_equal(x.acts, y.acts) for x, y in zip(a, c))
