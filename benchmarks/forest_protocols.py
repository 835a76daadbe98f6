"""The forest experiment as the authors' notebook runs it, with and without its demonstration labels.

A stand-alone re-implementation of the DAgger and DAeQuIL procedure of the authors'
``learners/imm.ipynb`` (gkswamy98/pillbox) on moma's forest layout (``moma.envs.forest``), written
to find out what moma's forest result depends on. It follows the notebook step by step:

- round 0 clones 10 *successful* demonstrations (5e3 Adam steps, MSE, batch 32); the policy is
  an MLP 4-64-64-1 (ReLU, linear output, clamped to [0, pi]) on raw features (bit, x, y, theta);
- rounds 1-9 roll the policy out 10 times (deterministic, from the same start) and ask the
  demonstrator to label every visited state (a uniform heading where it has no clear one);
- DAgger retrains the same network on everything (5e3 steps);
- DAeQuIL fits a discriminator 5-32-32-1 on the new round (1e3 steps; moments (bit, x, y, theta,
  |a - theta|) raw; loss E f(expert) - E f(learner) + 5 (penalty at the expert points + penalty at
  the learner points), target 0), then takes 2e3 policy steps on the mean over aggregated
  learner states of their round's f, times (1 - |D_0| / N), plus 5e-2 |D_0| / N times BC.

``--protocol`` picks the demonstration labels and the BC term (``--labels`` and ``--bc`` set each apart):

- ``authors``: as the notebook: each demonstration state is labelled with its own heading
  (``--labels headings``: ``U = trajs[:, -1]``, the action that led into it), and DAeQuIL's BC
  term compares a (32, 1) prediction with a (32,) target, which broadcasts to all 32 x 32 pairs
  (``--bc broadcast``: every prediction pulled to the batch's mean label);
- ``corrected``: each state labelled with the demonstrator's action there (``--labels actions``),
  and BC per sample (``--bc per-sample``).

Measured on layout 5 (one core, mean over rounds 1-9, one trial per seed, seeds 0-9 unless said):

    python benchmarks/forest_protocols.py dagger  --labels headings                 #  2.9 +- 0.7 (seeds 0-4)
    python benchmarks/forest_protocols.py dagger  --labels actions                  #  8.0 +- 2.8
    python benchmarks/forest_protocols.py daequil --labels headings --bc broadcast  # 13.5 +- 1.9 (seeds 0-7)
    python benchmarks/forest_protocols.py daequil --labels headings --bc per-sample #  3.4 +- 0.8
    python benchmarks/forest_protocols.py daequil --labels actions  --bc broadcast  # 16.8 +- 2.3
    python benchmarks/forest_protocols.py daequil --labels actions  --bc per-sample # 14.0 +- 2.4

About 2 minutes per trial (3 when the core is shared). The notebook's 4.7x (its own printout, rounds 1-9:
20.4 against 5.5) needs both departures: its labels sink DAgger (2.9), and its broadcast BC keeps
DAeQuIL afloat under them (13.5; with per-sample BC the labels sink DAeQuIL too, 3.4). With the
demonstrator's actions as labels the authors' procedure gives 2.1x with its BC term and 1.75x
per sample. moma runs the authors' BC term, weights and round 0 as DAeQuIL's forest preset
(``moma train dagger|daequil --env moma/Forest-v0``: 7.5 and 16.9, 2.25x).
"""

from __future__ import annotations

import argparse
import json
import math
import time

import numpy as np
import torch
from torch import nn

from moma.envs.forest import DEFAULT_LAYOUT_SEED, HEADING_GRID, SWERVE, Forest

START = np.array([50.0, 0.0, math.pi / 2])
LABELS = ("headings", "actions")  # round 0's labels: each state's own heading (the notebook's), or the action taken there
BC_TERMS = ("broadcast", "per-sample")  # DAeQuIL's BC term: (32, 1) against (32,) as the notebook, or per sample
PROTOCOLS = {"authors": ("headings", "broadcast"), "corrected": ("actions", "per-sample")}


class Notebook:
    """The notebook's forest, demonstrator, features and moments on one layout."""

    def __init__(self, layout_seed: int, protocol: str = "authors", labels: str | None = None, bc: str | None = None):
        if protocol not in PROTOCOLS:
            raise ValueError(f"protocol: expected one of {sorted(PROTOCOLS)}, got {protocol!r}")
        self.forest = Forest.from_seed(layout_seed)
        self.labels, self.bc = labels or PROTOCOLS[protocol][0], bc or PROTOCOLS[protocol][1]
        if self.labels not in LABELS or self.bc not in BC_TERMS:
            raise ValueError(f"labels: expected one of {LABELS}, bc: one of {BC_TERMS}; got {self.labels!r}, {self.bc!r}")

    def bit(self, pos: np.ndarray) -> np.ndarray:
        """(n, 3) positions (x, y, theta) -> (n, 1): blocked along the heading."""
        pos = np.asarray(pos, dtype=np.float64)
        return self.forest.blocked(pos[:, 0], pos[:, 1], pos[:, 2]).reshape(-1, 1)

    def expert(self, pos: np.ndarray, rng: np.random.Generator) -> float | None:
        x, y, theta = pos
        if self.bit(pos[None])[0, 0] == 0 and 0 < theta < math.pi:
            return float(theta)
        clear = self.forest.blocked(np.full_like(HEADING_GRID, x), np.full_like(HEADING_GRID, y), HEADING_GRID) == 0
        candidates = HEADING_GRID[clear & (np.abs(HEADING_GRID - theta) > SWERVE)]
        return float(rng.choice(candidates)) if len(candidates) else None

    def demonstrations(self, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """n successful demonstrations: states (m, 3) and their labels (m, 1) by the protocol."""
        states, labels = [], []
        while len(states) < n:
            pos, traj, acts, ok = START.copy(), [START.copy()], [], True
            while pos[1] < 100:
                theta = self.expert(pos, rng)
                if theta is None:
                    ok = False
                    break
                acts.append(theta)
                pos = step(pos, theta)
                if not 0 <= pos[0] <= 100:
                    ok = False
                    break
                traj.append(pos)
            if ok:
                traj = np.array(traj)
                states.append(traj)
                # the final state (y >= 100) is kept, as the notebook does; its action: keep the heading
                labels.append(traj[:, 2] if self.labels == "headings" else np.array(acts + [traj[-1, 2]]))
        return np.concatenate(states), np.concatenate(labels).reshape(-1, 1)

    def features(self, pos: np.ndarray) -> np.ndarray:
        return np.concatenate([self.bit(pos), np.asarray(pos, dtype=np.float64)], axis=1)

    def moments(self, pos: torch.Tensor, heading: torch.Tensor) -> torch.Tensor:
        bit = torch.as_tensor(self.bit(pos.numpy()), dtype=torch.float32)
        return torch.cat([bit, pos.float(), (heading.float().reshape(-1, 1) - pos[:, 2:3].float()).abs()], dim=1)

    def rollout(self, net: nn.Module) -> tuple[np.ndarray, np.ndarray, float]:
        """One deterministic flight: visited states, the headings chosen there, the score."""
        pos, traj, chosen = START.copy(), [START.copy()], []
        while pos[1] < 100:
            with torch.no_grad():
                feats = torch.as_tensor(self.features(pos[None]), dtype=torch.float32)
                theta = float(net(feats).clamp(0, math.pi)[0, 0])
            chosen.append(theta)
            if self.bit(np.array([[pos[0], pos[1], theta]]))[0, 0]:
                return np.array(traj), np.array(chosen), float(pos[1])
            pos = step(pos, theta)
            if not 0 <= pos[0] <= 100:
                return np.array(traj), np.array(chosen), 0.0
            traj.append(pos)
        return np.array(traj[:-1]), np.array(chosen), 100.0


def step(pos: np.ndarray, theta: float) -> np.ndarray:
    return np.array([pos[0] + 5 * math.cos(theta), pos[1] + 5 * math.sin(theta), theta])


def mlp(n_in: int, hidden: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(n_in, hidden), nn.ReLU(), nn.Linear(hidden, hidden), nn.ReLU(), nn.Linear(hidden, 1))


def clone(nb: Notebook, states: np.ndarray, labels: np.ndarray, net: nn.Module, steps: int = 5_000) -> None:
    opt = torch.optim.Adam(net.parameters(), lr=3e-4)
    x = torch.as_tensor(nb.features(states), dtype=torch.float32)
    y = torch.as_tensor(labels, dtype=torch.float32).reshape(-1, 1)
    for _ in range(steps):
        i = torch.randint(len(x), (32,))
        loss = ((net(x[i]) - y[i]) ** 2).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()


def penalty(f: nn.Module, points: torch.Tensor) -> torch.Tensor:
    points = points.detach().requires_grad_(True)
    (grad,) = torch.autograd.grad(f(points).sum(), points, create_graph=True)
    norm = torch.sqrt((grad**2).sum(1) + 1e-12)  # the notebook's form: (||g|| - 0)^2 with a guarded norm
    return (norm**2).mean()


def best_response(nb: Notebook, states: np.ndarray, learner: np.ndarray, expert: np.ndarray) -> nn.Module:
    f = mlp(5, 32)
    opt = torch.optim.Adam(f.parameters(), lr=3e-4)
    pos = torch.as_tensor(states)
    m_learner, m_expert = nb.moments(pos, torch.as_tensor(learner)), nb.moments(pos, torch.as_tensor(expert))
    for _ in range(1_000):
        i = torch.randint(len(pos), (32,))
        loss = f(m_expert[i]).mean() - f(m_learner[i]).mean() + 5 * (penalty(f, m_expert[i]) + penalty(f, m_learner[i]))
        opt.zero_grad()
        loss.backward()
        opt.step()
    f.requires_grad_(False)
    return f


def ftrl_step(nb: Notebook, states, labels, rounds, fs, net, opt, n_bc: int) -> None:
    pos = torch.as_tensor(states)
    feats = torch.as_tensor(nb.features(states), dtype=torch.float32)
    targets = torch.as_tensor(labels, dtype=torch.float32).reshape(-1)
    n = len(states)
    for _ in range(2_000):
        b = torch.randint(n_bc, (32,))
        pred = net(feats[b]).clamp(0, math.pi)  # (32, 1)
        bc = ((pred - targets[b]) ** 2).mean() if nb.bc == "broadcast" else ((pred[:, 0] - targets[b]) ** 2).mean()
        i = n_bc + torch.randint(n - n_bc, (32,))
        m = nb.moments(pos[i], net(feats[i]).clamp(0, math.pi))
        which = rounds[i.numpy()]
        values = torch.zeros(32)
        for r in np.unique(which):  # each state scored by its own round's f
            mask = torch.as_tensor(which == r)
            values = values + torch.where(mask, fs[int(r)](m).reshape(-1), torch.zeros(32))
        loss = values.mean() * (1 - n_bc / n) + 5e-2 * bc * (n_bc / n)
        opt.zero_grad()
        loss.backward()
        opt.step()


def trial(algorithm: str, nb: Notebook, seed: int) -> list[float]:
    rng = np.random.default_rng(seed)
    torch.manual_seed(seed)
    states, labels = nb.demonstrations(10, rng)
    net = mlp(4, 64)
    opt = torch.optim.Adam(net.parameters(), lr=3e-4)
    clone(nb, states, labels, net)
    scores = [nb.rollout(net)[2]]
    rounds, fs, n_bc = np.zeros(len(states), dtype=int), {}, len(states)
    for r in range(1, 10):
        flights = [nb.rollout(net) for _ in range(10)]
        new = np.concatenate([f[0] for f in flights])
        chosen = np.concatenate([f[1] for f in flights])
        asked = [nb.expert(p, rng) for p in new]
        new_labels = np.array([a if a is not None else math.pi * rng.random() for a in asked]).reshape(-1, 1)
        if algorithm == "daequil":
            fs[r] = best_response(nb, new, chosen.reshape(-1, 1), new_labels)
        states, labels = np.concatenate([states, new]), np.concatenate([labels, new_labels])
        rounds = np.concatenate([rounds, np.full(len(new), r)])
        if algorithm == "dagger":
            clone(nb, states, labels, net)
        else:
            ftrl_step(nb, states, labels, rounds, fs, net, opt, n_bc)
        scores.append(nb.rollout(net)[2])
    return scores


def seed_range(text: str) -> list[int]:
    lo, _, hi = text.partition("-")
    return list(range(int(lo), int(hi or lo) + 1))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("algorithm", choices=["dagger", "daequil"])
    parser.add_argument("--protocol", choices=sorted(PROTOCOLS), default="authors",
                        help="authors: the notebook's labels and BC term; corrected: neither (default: authors)")
    parser.add_argument("--labels", choices=LABELS, help="override the protocol's round-0 labels")
    parser.add_argument("--bc", choices=BC_TERMS, help="override the protocol's DAeQuIL BC term")
    parser.add_argument("--seeds", type=seed_range, default=seed_range("0-9"), help="trial seeds, e.g. 0-9 (default)")
    parser.add_argument("--layout", type=int, default=DEFAULT_LAYOUT_SEED, help="forest layout seed (default: moma's)")
    args = parser.parse_args()
    torch.set_num_threads(1)
    nb = Notebook(args.layout, args.protocol, args.labels, args.bc)
    name = f"{args.protocol}" if (nb.labels, nb.bc) == PROTOCOLS[args.protocol] else f"labels={nb.labels} bc={nb.bc}"
    per_trial, t0 = [], time.time()
    for seed in args.seeds:
        scores = trial(args.algorithm, nb, seed)
        per_trial.append(scores)
        print(f"{args.algorithm} {name} seed {seed}: {[round(s, 1) for s in scores]}, "
              f"rounds 1-9 {np.mean(scores[1:]):.1f} ({time.time() - t0:.0f} s)", flush=True)
    means = np.array(per_trial)[:, 1:].mean(axis=1)
    se = means.std(ddof=1) / math.sqrt(len(means)) if len(means) > 1 else float("nan")
    print(json.dumps({"algorithm": args.algorithm, "labels": nb.labels, "bc": nb.bc, "layout": args.layout,
                      "seeds": args.seeds, "mean_rounds_1_9": float(means.mean()), "se": float(se),
                      "per_round": np.array(per_trial).mean(axis=0).round(2).tolist()}))


if __name__ == "__main__":
    main()
