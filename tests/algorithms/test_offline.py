"""The shared offline machinery: stacked networks equal separate runs, reproducibility,
per-network clipping, the single-backward ValueDICE step, each player improving its objective."""

import dataclasses

import numpy as np

import pytest
import torch

from moma.algorithms import advil, bc, valuedice
from moma.algorithms import offline as O

from moma.data import Dataset, Trajectory


def pendulum_data(n_trajectories: int = 3, length: int = 40, seed: int = 0, terminated_first: bool = False) -> O.OfflineData:
    """Pendulum-shaped (obs 3, action 1 in [-2, 2]) trajectories with a fixed linear expert."""
    rng = np.random.default_rng(seed)
    trajs = []
    for i in range(n_trajectories):
        obs = rng.uniform(-1, 1, size=(length + 1, 3)).astype(np.float32)
        acts = np.clip(obs[:-1] @ np.array([[1.5], [-1.0], [0.5]], np.float32), -2, 2).astype(np.float32)
        term = terminated_first and i == 0
        trajs.append(Trajectory(obs=obs, acts=acts, terminated=term, truncated=not term))
    return O.prepare_data(Dataset(trajs, env_id="Pendulum-v1"), "Pendulum-v1")


def cartpole_data(n_trajectories: int = 3, length: int = 30, seed: int = 0) -> O.OfflineData:
    rng = np.random.default_rng(seed)
    trajs = []
    for _ in range(n_trajectories):
        obs = rng.uniform(-0.2, 0.2, size=(length + 1, 4)).astype(np.float32)
        acts = (obs[:-1, 2] + 0.5 * obs[:-1, 3] > 0).astype(np.int64)
        trajs.append(Trajectory(obs=obs, acts=acts, terminated=True, truncated=False))
    return O.prepare_data(Dataset(trajs, env_id="CartPole-v1"), "CartPole-v1")


@pytest.fixture(autouse=True, scope="module")
def one_thread():
    """One torch thread: these networks are tiny, and threads only fight on a shared machine."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)

SMALL = {"hidden": (16, 16), "hidden_discrete": (16, 16), "progress": False, "log_every": 10}


def small(module, **kw):
    cfg = module.Config(**{**SMALL, **kw})
    if module is advil or module is valuedice or module is bc:
        cfg = dataclasses.replace(cfg, batch_size=kw.get("batch_size", 32))
    return cfg


def params_of(learner, k):
    nets = [learner.pi] + [n for n in (getattr(learner, "f", None), getattr(learner, "nu", None)) if n is not None]
    return [p[k].detach().clone() for net in nets for p in net.parameters()]


@pytest.mark.parametrize("module", [bc, advil, valuedice])
def test_stacked_seeds_equal_separate_runs(module):
    """Seeds trained stacked give the networks of separate runs: the same functions to float
    rounding. (Adam turns rounding-level gradients of a dead ReLU unit into lr-sized steps, so
    such a unit's bias may differ by up to about steps * lr; its output does not.)"""
    data = pendulum_data(terminated_first=True)
    steps = 20
    cfg = small(module, steps=steps, **({"clip_after": 0.0, "max_grad_norm": 0.5} if module is advil else {}))
    stacked = module.STACK(cfg, data, [3, 5])
    O.fit(stacked, steps, log_every=10, progress=False)
    obs = data.dataset.pairs()[0]
    for k, seed in enumerate([3, 5]):
        alone = module.STACK(cfg, data, [seed])
        O.fit(alone, steps, log_every=10, progress=False)
        for a, b in zip(params_of(stacked, k), params_of(alone, 0)):
            torch.testing.assert_close(a, b, rtol=0, atol=steps * 1e-3 * 1.5)
        np.testing.assert_allclose(stacked.policy(k).act(obs), alone.policy(0).act(obs), rtol=1e-4, atol=1e-5)


@pytest.mark.parametrize("module", [bc, advil, valuedice])
def test_same_seed_same_numbers_and_other_seed_differs(module):
    data = pendulum_data()
    cfg = small(module, steps=20)
    runs = []
    for seed in (1, 1, 2):
        learner = module.STACK(cfg, data, [seed])
        O.fit(learner, 20, log_every=10, progress=False)
        runs.append(params_of(learner, 0))
    assert all(torch.equal(a, b) for a, b in zip(runs[0], runs[1]))
    assert not all(torch.equal(a, b) for a, b in zip(runs[0], runs[2]))


def test_discrete_learners_run_and_give_categorical_policies():
    data = cartpole_data()
    for module in (bc, advil, valuedice):
        learner = module.STACK(small(module, steps=10), data, [0])
        O.fit(learner, 10, log_every=5, progress=False)
        policy = learner.policy(0)
        assert policy.head == "categorical"
        assert set(policy.act(data.dataset.pairs()[0]).tolist()) <= {0, 1}


def test_clip_grad_norm_stacked_is_torchs_rule_per_network():
    g = torch.Generator().manual_seed(0)
    params = [torch.randn(3, 4, 5, generator=g, requires_grad=True), torch.randn(3, 4, generator=g, requires_grad=True)]
    for p in params:
        p.grad = torch.randn(p.shape, generator=g) * torch.tensor([0.01, 1.0, 10.0]).view(-1, *[1] * (p.dim() - 1))
    expected = []
    for k in range(3):
        copies = [p[k].detach().clone().requires_grad_(True) for p in params]
        for c, p in zip(copies, params):
            c.grad = p.grad[k].clone()
        torch.nn.utils.clip_grad_norm_(copies, 1.0)
        expected.append([c.grad for c in copies])
    O.clip_grad_norm_stacked(params, 1.0)
    for k in range(3):
        for p, e in zip(params, expected[k]):
            torch.testing.assert_close(p.grad[k], e)


def test_valuedice_single_backward_gives_each_players_own_gradient():
    data = pendulum_data(terminated_first=True)
    learner = valuedice.ValueDICEStack(small(valuedice, steps=1), data, [0])
    batch = {k: v[0] for k, v in learner.draw_chunk(1).items()}
    params = learner.nu_params + learner.pi_params
    j, gp, ortho, _ = learner.terms(batch, reverse=True)
    combined = torch.autograd.grad((j + gp + ortho).sum(), params)
    j, gp, ortho, _ = learner.terms(batch, reverse=False)
    nu_loss, pi_loss = valuedice.valuedice_losses(j, gp, ortho)
    want = list(torch.autograd.grad(nu_loss.sum(), learner.nu_params, retain_graph=True))
    want += list(torch.autograd.grad(pi_loss.sum(), learner.pi_params))
    for got, w in zip(combined, want):
        torch.testing.assert_close(got, w, rtol=1e-5, atol=1e-7)
    assert any(w.abs().sum() > 0 for w in want[len(learner.nu_params):])  # pi does get a gradient


def _metric_curve(module, cfg, data, key, steps=200):
    learner = module.STACK(cfg, data, [0])
    curve = []
    O.fit(learner, steps, log_every=20, progress=False, on_chunk=lambda s, m: curve.append(float(m[key][0])))
    return curve


def test_advil_critic_improves_its_objective_with_the_policy_frozen():
    data = pendulum_data()
    curve = _metric_curve(advil, small(advil, steps=200, lr=0.0, lr_f=1e-3), data, "gap")
    assert curve[-1] > curve[0] + 0.05  # f maximises the gap


def test_advil_policy_improves_its_objective_with_the_critic_frozen():
    data = pendulum_data()
    curve = _metric_curve(advil, small(advil, steps=200, lr_f=0.0, lr=1e-3), data, "pi_loss")
    assert curve[-1] < curve[0] - 0.01  # pi minimises gap + regularisers


def test_valuedice_players_improve_their_objectives_with_the_other_frozen():
    data = pendulum_data()
    nu_curve = _metric_curve(valuedice, small(valuedice, steps=200, lr=0.0, lr_nu=1e-3, gp_weight=0.0), data, "objective")
    assert nu_curve[-1] < nu_curve[0] - 0.01  # nu minimises J
    pi_curve = _metric_curve(valuedice, small(valuedice, steps=200, lr_nu=0.0, lr=1e-3), data, "objective")
    assert pi_curve[-1] > pi_curve[0]  # pi maximises J


def test_bc_fits_the_expert_actions():
    data = pendulum_data(n_trajectories=5)
    curve = _metric_curve(bc, small(bc, steps=300, hidden=(64, 64)), data, "mse", steps=300)
    assert curve[-1] < 0.2 * curve[0]


def test_policy_export_matches_the_trained_network(tmp_path):
    from moma.policies import load_policy

    data = pendulum_data()
    for module, kw in ((bc, {}), (bc, {"activation": "tanh"}), (advil, {}), (valuedice, {})):
        learner = module.STACK(small(module, steps=5, **kw), data, [0, 1])
        O.fit(learner, 5, log_every=5, progress=False)
        obs = data.dataset.pairs()[0][:8]
        policy = learner.policy(1)
        path = policy.save(tmp_path / f"{module.NAME}-{len(kw)}.zip")
        again = load_policy(path)
        with torch.no_grad():
            raw = learner.pi(torch.as_tensor(data.normalize(obs)).unsqueeze(0).expand(2, -1, -1).contiguous())[1]
        if module is valuedice:
            raw = raw[:, :1]
        unit = torch.tanh(raw) if policy.squash == "tanh" else raw
        expected = data.scaler.from_unit(unit.clamp(-1, 1).numpy())
        torch.testing.assert_close(torch.as_tensor(again.act(obs)), torch.as_tensor(expected), rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("seeds", [[0], [0, 1, 2]])
def test_bc_manual_backward_follows_the_autograd_path(seeds):
    """BC's graph-free MSE step (the default) trains the same networks as the autograd step."""
    data = pendulum_data()
    runs = []
    for manual in (True, False):
        learner = bc.BCStack(small(bc), data, seeds)
        assert learner.manual_backward
        learner.manual_backward = manual
        batches = learner.draw_chunk(20)
        grads = []
        for t in range(20):
            metrics = learner.update(t, {k: v[t] for k, v in batches.items()})
            grads.append([p.grad.clone() for p in learner.params])
        runs.append(([p.detach().clone() for p in learner.params], grads, metrics["mse"]))
    (p_manual, g_manual, mse_manual), (p_auto, g_auto, mse_auto) = runs
    for step_m, step_a in zip(g_manual, g_auto):
        for a, b in zip(step_m, step_a):
            torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-5)
    for a, b in zip(p_manual, p_auto):
        torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-5)
    torch.testing.assert_close(mse_manual, mse_auto, rtol=1e-4, atol=1e-6)


def test_adam_steps_equal_single_tensor_adam_with_transposed_gradients():
    """torch's fused CPU Adam misreads gradients laid out unlike their parameters (stacked bmm
    backward gives transposed ones); set_grads lays them out so make_adam's step is Adam's."""
    g = torch.Generator().manual_seed(0)
    start = torch.randn(3, 16, 5, generator=g)
    grads = [torch.randn(3, 5, 16, generator=g).transpose(1, 2) for _ in range(3)]  # non-contiguous
    results = []
    for make in (O.make_adam, lambda ps, lr: torch.optim.Adam(ps, lr=lr, foreach=False)):
        p = start.clone().requires_grad_(True)
        opt = make([p], 1e-3)
        for grad in grads:
            O.set_grads([p], [grad])
            opt.step()
        results.append(p.detach())
    torch.testing.assert_close(results[0], results[1])


def test_advil_preset_trains_ant_for_c3s_100k_steps():
    from moma import AdVIL

    assert AdVIL.config_for("AntBulletEnv-v0").steps == 100_000
    assert AdVIL.config_for("HalfCheetahBulletEnv-v0").steps == 50_000
    assert AdVIL.config_for("AntBulletEnv-v0", steps=7).steps == 7  # overrides win


def test_bc_tanh_network_fits_and_bad_activation_is_refused():
    data = pendulum_data(n_trajectories=5)
    curve = _metric_curve(bc, small(bc, steps=300, hidden=(64, 64), activation="tanh"), data, "mse", steps=300)
    assert curve[-1] < 0.2 * curve[0]
    with pytest.raises(O.ConfigError, match="activation"):
        bc.STACK(small(bc, activation="sigmoid"), data, [0])
