"""Forest navigation (the paper's Figure 4 and Appendix D), as the authors coded it.

A drone at fixed speed flies up through 100 trees and chooses its heading every step. The layout is
drawn once from a seed: tree i has centre (10 floor(i / 10) + 5u, 5 + 10 (i mod 10) + 5u') and
radius 2 + u'', with u, u', u'' ~ U[0, 1]. The state is (x, y, theta), starting at (50, 0, pi / 2);
the action is the new heading in [0, pi] (clipped); a step moves 5 m along it.

The perception bit is 1 when the midpoint or the endpoint of the next 5 m step along the current
heading lies inside a tree. A crash is the same test on the step about to be taken (the drone then
stops where it is). The episode ends on a crash (score: the y reached), on leaving x in [0, 100] (score 0) or at y >= 100 (score 100). The
per-step reward is the change of score, so an episode's return is its score: the final longitudinal
position the paper reports.

The learner observes (x, y, theta, bit). The scripted demonstrator keeps its heading while the way
is clear and the heading lies in (0, pi); otherwise it picks uniformly among the clear headings of a
0.1 rad grid of [0, pi) that differ from the current one by more than pi / 4, and gives up (keeps
its heading) when none is clear. Its swerves go both ways, which is why a mean-action regressor
flies into trees.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import gymnasium as gym
import numpy as np

N_TREES = 100
ARENA_X = (0.0, 100.0)
GOAL_Y = 100.0
STEP = 5.0
START = (50.0, 0.0, math.pi / 2)
#: The layout every run uses unless told otherwise: ``paper_like_layout_seed()``'s answer (a test
#: checks it). The authors drew one layout with an unknown seed; their Figure 4 and text ("DAgger
#: ... crashes into the first tree it sees", 5.5 m on average) need a tree right ahead of the start.
DEFAULT_LAYOUT_SEED = 5
HEADING_GRID = np.arange(0.0, math.pi, 0.1)  # the demonstrator's candidate headings
SWERVE = math.pi / 4


@dataclass(frozen=True)
class Forest:
    """A tree layout: centres (100, 2) and radii (100,)."""

    centres: np.ndarray
    radii: np.ndarray

    @classmethod
    def from_seed(cls, seed: int = DEFAULT_LAYOUT_SEED) -> "Forest":
        rng = np.random.default_rng(seed)
        i = np.arange(N_TREES)
        u, u2, u3 = rng.random(N_TREES), rng.random(N_TREES), rng.random(N_TREES)
        centres = np.stack([10.0 * (i // 10) + 5.0 * u, 5.0 + 10.0 * (i % 10) + 5.0 * u2], axis=1)
        return cls(centres=centres, radii=2.0 + u3)

    def inside(self, points: np.ndarray) -> np.ndarray:
        """Whether each point (..., 2) lies inside any tree: (...,) bool."""
        points = np.asarray(points, dtype=np.float64)
        d2 = ((points[..., None, :] - self.centres) ** 2).sum(-1)
        return (d2 < self.radii**2).any(-1)

    def blocked(self, x: np.ndarray, y: np.ndarray, heading: np.ndarray) -> np.ndarray:
        """1 where the midpoint or the endpoint of a 5 m step from (x, y) along heading is in a tree.

        Broadcasts over x, y and heading; returns float (0.0 or 1.0)."""
        x, y, heading = np.broadcast_arrays(*(np.asarray(v, dtype=np.float64) for v in (x, y, heading)))
        dx, dy = np.cos(heading), np.sin(heading)
        mid = np.stack([x + 0.5 * STEP * dx, y + 0.5 * STEP * dy], axis=-1)
        end = np.stack([x + STEP * dx, y + STEP * dy], axis=-1)
        return (self.inside(mid) | self.inside(end)).astype(np.float64)


class ForestEnv(gym.Env):
    """Gymnasium environment. Observation (x, y, theta, bit); action: heading, Box(0, pi, (1,))."""

    metadata = {"render_modes": ["rgb_array"]}

    def __init__(self, layout_seed: int = DEFAULT_LAYOUT_SEED, max_steps: int = 200, render_mode: str | None = None):
        self.forest = Forest.from_seed(layout_seed)
        self.layout_seed = layout_seed
        self.max_steps = max_steps
        self.render_mode = render_mode
        self.observation_space = gym.spaces.Box(
            low=np.array([-np.inf, -np.inf, 0.0, 0.0], dtype=np.float32),
            high=np.array([np.inf, np.inf, math.pi, 1.0], dtype=np.float32),
        )
        self.action_space = gym.spaces.Box(low=0.0, high=math.pi, shape=(1,), dtype=np.float32)
        self._state = np.array(START, dtype=np.float64)
        self._path: list[tuple[float, float]] = []
        self._t = 0

    def _obs(self) -> np.ndarray:
        x, y, theta = self._state
        bit = self.forest.blocked(x, y, theta)
        return np.array([x, y, theta, bit], dtype=np.float32)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)  # the start and the layout are fixed; the seed is for the caller's records
        self._state = np.array(START, dtype=np.float64)
        self._path = [(START[0], START[1])]
        self._t = 0
        return self._obs(), {"score": 0.0}

    def step(self, action):
        x, y, theta = self._state
        heading = float(np.clip(np.asarray(action, dtype=np.float64).reshape(-1)[0], 0.0, math.pi))
        crashed = bool(self.forest.blocked(x, y, heading))
        old_score = max(0.0, min(y, GOAL_Y))
        self._t += 1
        if crashed:  # the drone stops at the tree: the score is the y reached before it
            self._state = np.array([x, y, heading])
            terminated, outcome, score = True, "crash", old_score
        else:
            nx, ny = x + STEP * math.cos(heading), y + STEP * math.sin(heading)
            self._state = np.array([nx, ny, heading])
            self._path.append((nx, ny))
            terminated, outcome, score = False, None, max(0.0, min(ny, GOAL_Y))
            if not ARENA_X[0] <= nx <= ARENA_X[1]:
                terminated, outcome, score = True, "left the arena", 0.0
            elif ny >= GOAL_Y:
                terminated, outcome, score = True, "through", GOAL_Y
        truncated = not terminated and self._t >= self.max_steps
        info = {"score": score, "crashed": crashed}
        if outcome:
            info["outcome"] = outcome
        return self._obs(), score - old_score, terminated, truncated, info

    @property
    def path(self) -> np.ndarray:
        return np.array(self._path)

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        fig = render_forest(self.forest, [self.path])
        fig.canvas.draw()
        image = np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()
        import matplotlib.pyplot as plt

        plt.close(fig)
        return image


class ForestDemonstrator:
    """The scripted, multimodal demonstrator. Fits moma's ``Expert`` interface.

    It is stochastic by nature (a swerve picks uniformly among clear headings); ``deterministic``
    is accepted for the interface and changes nothing. Randomness comes from ``rng`` or, when none
    is passed, from its own generator seeded at construction.
    """

    def __init__(self, layout_seed: int = DEFAULT_LAYOUT_SEED, seed: int = 0):
        self.forest = Forest.from_seed(layout_seed)
        env = ForestEnv(layout_seed)
        self.observation_space, self.action_space = env.observation_space, env.action_space
        self.rng = np.random.default_rng(seed)

    def act(self, obs: np.ndarray, deterministic: bool = True, rng: np.random.Generator | None = None) -> np.ndarray:
        rng = rng or self.rng
        obs = np.asarray(obs, dtype=np.float64)
        single = obs.ndim == 1
        obs = np.atleast_2d(obs)
        actions = np.empty((len(obs), 1), dtype=np.float32)
        for i, (x, y, theta, _bit) in enumerate(obs):
            # The perception bit is recomputed rather than read, so full or learner observations work.
            clear_ahead = not self.forest.blocked(x, y, theta)
            if clear_ahead and 0.0 < theta < math.pi:
                actions[i, 0] = theta
                continue
            grid_blocked = self.forest.blocked(x, y, HEADING_GRID)
            candidates = HEADING_GRID[(grid_blocked == 0) & (np.abs(HEADING_GRID - theta) > SWERVE)]
            actions[i, 0] = rng.choice(candidates) if len(candidates) else theta
        return actions[0] if single else actions


def straight_score(forest: Forest) -> float:
    """The score of flying straight up from the start (what a mean-heading regressor does)."""
    x, y, heading = START
    while y < GOAL_Y and not forest.blocked(x, y, heading):
        y += STEP
    return min(y, GOAL_Y)


def demonstrator_score(layout_seed: int, episodes: int = 100, seed: int = 0) -> float:
    """The scripted demonstrator's mean score on a layout over ``episodes`` episodes."""
    env, expert = ForestEnv(layout_seed), ForestDemonstrator(layout_seed, seed=seed)
    total = 0.0
    for _ in range(episodes):
        obs, _ = env.reset()
        done = False
        while not done:
            obs, reward, terminated, truncated, _ = env.step(expert.act(obs))
            total += reward
            done = terminated or truncated
    return total / episodes


def paper_like_layout_seed(max_seed: int = 1000) -> int:
    """The first layout seed with a tree dead ahead of the start (flying straight crashes on the
    first step), as the paper's forest has: its DAgger "crashes into the first tree it sees" and
    scores 5.5 m on average. Layout 0, say, lets a straight flight reach 10 m, and DAgger there
    scores about 27. The demonstrator's score is not part of the rule: its standard error over 100
    episodes, about 5, is the size of any difference from the paper's 65 (``demonstrator_score``:
    60.5 on layout 5 over 600 episodes, 60.4 on layout 0 over 100)."""
    for seed in range(max_seed):
        if straight_score(Forest.from_seed(seed)) == 0.0:
            return seed
    raise ValueError(f"no layout seed below {max_seed} has a tree dead ahead of the start")


def render_forest(forest: Forest, paths=(), labels=None, colors=None, title: str | None = None, ax=None):
    """A matplotlib figure of the forest with paths (each (n, 2)) drawn on it."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle

    if ax is None:
        fig, ax = plt.subplots(figsize=(5, 5))
    else:
        fig = ax.figure
    for (cx, cy), r in zip(forest.centres, forest.radii):
        ax.add_patch(Circle((cx, cy), r, color="forestgreen", alpha=0.7, lw=0))
    for k, path in enumerate(paths):
        path = np.asarray(path)
        ax.plot(
            path[:, 0],
            path[:, 1],
            lw=1.2,
            alpha=0.8,
            color=None if colors is None else colors[k % len(colors)],
            label=None if labels is None else labels[k],
        )
    ax.set_xlim(-5, 105)
    ax.set_ylim(-5, 105)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    if title:
        ax.set_title(title)
    if labels is not None:
        ax.legend(loc="lower right", fontsize=7)
    return fig
