import json
import zipfile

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


# -- SB3 zips load without unpickling, and act as SB3's .load (issue 16) -------------------------


def _sb3_zip(tmp_path, algo, env_id, **kwargs):
    import stable_baselines3 as sb3

    model = getattr(sb3, algo)("MlpPolicy", env_id, device="cpu", seed=0, **kwargs)
    path = tmp_path / f"{algo}.zip"
    model.save(path)
    return path


def _edit_data(path, edit):
    """Rewrite the JSON ``data`` member of an SB3 zip with ``edit(data)``."""
    with zipfile.ZipFile(path) as zf:
        members = {name: zf.read(name) for name in zf.namelist()}
    data = json.loads(members["data"])
    edit(data)
    members["data"] = json.dumps(data).encode()
    with zipfile.ZipFile(path, "w") as zf:
        for name, content in members.items():
            zf.writestr(name, content)


def _no_sb3_load(monkeypatch):
    from stable_baselines3.common.base_class import BaseAlgorithm

    def refuse(*args, **kwargs):
        raise AssertionError("SB3's unpickling loader was called")

    monkeypatch.setattr(BaseAlgorithm, "load", classmethod(refuse))


@pytest.mark.parametrize(
    "algo,env_id,kwargs",
    [
        ("PPO", "CartPole-v1", {}),
        ("SAC", "Pendulum-v1", "sac-bullet"),  # gSDE, 256x256, log_std_init: moma's Bullet preset
        ("SAC", "Pendulum-v1", "sac-pendulum"),
        ("DQN", "CartPole-v1", {"policy_kwargs": {"net_arch": [32, 32]}}),  # SQIL's and AdRIL's discrete learner
        ("TD3", "Pendulum-v1", {}),
        ("A2C", "Pendulum-v1", {}),  # its policy_kwargs hold a class (RMSprop): a pickled dict
        ("PPO", "Pendulum-v1", {"use_sde": True, "policy_kwargs": {"activation_fn": __import__("torch").nn.ReLU, "net_arch": {"pi": [32], "vf": [16]}}}),
    ],
)
def test_sb3_zips_load_without_unpickling_and_act_as_sb3_load(tmp_path, monkeypatch, algo, env_id, kwargs):
    import stable_baselines3 as sb3

    from moma.experts.presets import PRESETS

    if isinstance(kwargs, str):
        kwargs = {k: v for k, v in PRESETS[kwargs].kwargs.items() if k not in ("buffer_size", "learning_starts")}
    path = _sb3_zip(tmp_path, algo, env_id, **kwargs)
    reference = getattr(sb3, algo).load(path, device="cpu")
    obs = np.stack([reference.observation_space.sample() for _ in range(64)])
    expected, _ = reference.predict(obs, deterministic=True)
    _no_sb3_load(monkeypatch)
    for env in (env_id, None):  # spaces from the environment, or read from the zip
        expert = load_expert(path, env)
        np.testing.assert_array_equal(expert.act(obs), expected)
        assert expert.act(obs[0]).shape == reference.predict(obs[0], deterministic=True)[0].shape


def test_moma_trained_experts_load_without_the_opt_in(cartpole_expert_dir, monkeypatch):
    from stable_baselines3 import PPO

    reference = PPO.load(cartpole_expert_dir / "expert.zip", device="cpu")
    obs = np.random.default_rng(0).normal(size=(128, 4)).astype(np.float32)
    _no_sb3_load(monkeypatch)
    expert = load_expert(cartpole_expert_dir, "CartPole-v1")
    np.testing.assert_array_equal(expert.act(obs), reference.predict(obs, deterministic=True)[0])


def test_an_sb3_zip_moma_cannot_rebuild_needs_the_opt_in(tmp_path):
    path = _sb3_zip(tmp_path, "PPO", "CartPole-v1")

    def other_class(data):
        data["policy_class"]["__init__"] = "<function MyPolicy.__init__ at 0x0>"

    _edit_data(path, other_class)
    with pytest.raises(DataError, match=r"PPO.zip: its policy class is stable_baselines3.common.policies.MyPolicy, not one of SB3's MLP policies .*unpickle parts of this file.*trusted=True \(CLI: --trusted\)"):
        load_expert(path, "CartPole-v1")
    assert load_expert(path, "CartPole-v1", trusted=True).act(np.zeros((2, 4), dtype=np.float32)).shape == (2,)


def test_sb3_spaces_come_from_the_environment_when_the_zip_does_not_print_them(tmp_path):
    path = _sb3_zip(tmp_path, "SAC", "Pendulum-v1", learning_starts=10, buffer_size=100)
    _edit_data(path, lambda data: data["observation_space"].update(low="[-1. ... -8.]"))
    with pytest.raises(DataError, match=r"observation_space's bounds are not printed in full; give the environment .*trusted=True"):
        load_expert(path)
    assert load_expert(path, "Pendulum-v1").act(np.zeros((1, 3), dtype=np.float32)).shape == (1, 1)
    with pytest.raises(DataError, match=r"SAC.zip: the expert's observation_space is .* CartPole-v1 has"):
        load_expert(path, "CartPole-v1")


def test_sb3_zips_with_lying_sizes_or_weights_are_refused(tmp_path):
    path = _sb3_zip(tmp_path, "PPO", "CartPole-v1")
    _edit_data(path, lambda data: data.update(policy_kwargs={"net_arch": [10**7, 10**7]}))
    with pytest.raises(DataError, match=r"net_arch \[10000000, 10000000\] needs .* weights, policy.pth holds"):
        load_expert(path, "CartPole-v1")  # refused before building 10^14 weights
    _edit_data(path, lambda data: data.update(policy_kwargs={"net_arch": [32, 32]}))
    with pytest.raises(DataError, match=r"policy.pth' does not fit the policy member 'data' describes"):
        load_expert(path, "CartPole-v1")
    with pytest.raises(DataError, match=r"PPO.zip: the expert's observation_space is .*Pendulum-v1 has"):
        load_expert(_sb3_zip(tmp_path, "PPO", "CartPole-v1"), "Pendulum-v1")


def test_load_expert_refuses_what_is_not_a_regular_file(tmp_path):
    import os

    os.mkfifo(tmp_path / "pipe.zip")
    with pytest.raises(DataError, match=r"pipe.zip: is a FIFO \(named pipe\), not a regular file"):
        load_expert(tmp_path / "pipe.zip", "CartPole-v1")
    (tmp_path / "loop.zip").symlink_to(tmp_path / "loop.zip")
    with pytest.raises(DataError, match=r"loop.zip: too many levels of symbolic links"):
        load_expert(tmp_path / "loop.zip", "CartPole-v1")
