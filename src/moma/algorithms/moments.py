"""Moment maps m(s, a) for DAeQuIL: what its discriminators compare between learner and expert.

DAeQuIL (supplementary B.3) matches on-policy Q moments: each round's discriminator f_i is a
function of m(s, a), and the policy is pushed to make E[f_i(m(s, pi(s)))] small. The user chooses
m. A moment map is any callable ``m(obs, action) -> (n, dim)`` tensor with a ``dim`` attribute,
differentiable in ``action`` (the policy's gradient flows through it):

- ``obs``: (n, obs_dim) float tensor, the states the discriminator reads (the full state on the
  truncated LunarLander, see ``DAeQuILConfig.f_obs``);
- ``action``: the action *representation*: for discrete actions the (n, n_actions) probabilities
  (the learner's softmax, the expert's one-hot), for continuous actions the (n, act_dim) action in
  the environment's units (the forest: the heading in radians).

``StateActionMoments`` is the default, (s, a) itself. ``ForestMoments`` is Appendix D's choice:
the crash indicator, the state and |proposed heading - current heading|.
"""

from __future__ import annotations

import math
from typing import Protocol, runtime_checkable

import numpy as np
import torch

from moma.errors import ConfigError


@runtime_checkable
class MomentMap(Protocol):
    dim: int

    def __call__(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor: ...


class StateActionMoments:
    """m(s, a) = (s, a): the state and the action representation side by side (the default)."""

    def __init__(self, obs_dim: int, act_dim: int):
        self.obs_dim, self.act_dim = int(obs_dim), int(act_dim)
        self.dim = self.obs_dim + self.act_dim

    def __call__(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return torch.cat([obs.reshape(len(obs), -1).float(), action.reshape(len(action), -1).float()], dim=-1)

    def __repr__(self) -> str:
        return f"StateActionMoments(obs_dim={self.obs_dim}, act_dim={self.act_dim})"


#: How ForestMoments computes the crash indicator at the proposed heading (see its docstring).
CRASH_MODES = ("soft", "hard", "bit")


#: The units of ForestMoments' state part (see its docstring).
FOREST_UNITS = ("unit", "metres")


class ForestMoments:
    """Appendix D's moments for the forest: (crash, x / 100, y / 100, theta / pi, bit, |a - theta|).

    ``obs`` is the forest observation (x, y, theta, bit) in metres and radians; ``action`` the
    proposed heading (n, 1) in radians. The paper's two moments are the crash indicator and the
    absolute heading change |a - theta|; the (scaled) state rides along so that f can condition on
    where the drone is. |a - theta| is differentiable in a (its kink at a = theta is where an MSE
    learner sits, and either side lowers f when the expert's swerves are large: the swerve
    direction is left to the policy, which is why DAeQuIL can swerve where DAgger averages).

    The crash indicator, ``Forest.blocked(x, y, a)`` at the *proposed* heading, is a step function
    of a: its gradient is zero almost everywhere, so it cannot steer the policy by itself. Modes:

    - ``"soft"`` (default): a smooth surrogate. For the midpoint and the endpoint of the 5 m step
      along a, ``sigmoid((radius - distance to the tree's centre) / temperature)``, maximised over
      the trees and the two points. It equals the hard indicator up to a band of ``temperature``
      metres around each trunk and has a gradient that points away from the nearest tree, so a
      discriminator that learned "crashing is the learner's, not the expert's" tells the policy
      which way to turn. The demonstrator itself chooses headings by this very test (on a grid).
    - ``"hard"``: the exact indicator, computed with ``Forest.blocked`` and detached: f sees it,
      the policy gets its gradient only through |a - theta| (and f's use of the crash bit).
    - ``"bit"``: the perception bit of the observation (blocked along the *current* heading): the
      paper's "perception system's imminent crash indicator", a function of s alone, so it only
      tells f *when* the expert makes large heading changes.

    ``units``: ``"unit"`` (default) scales the state part to about [0, 1] (x / 100, y / 100,
    theta / pi); ``"metres"`` keeps it in metres and radians, as the authors' notebook does. The
    units matter because f's gradient penalty charges its slope per unit of each moment: in
    metres f can tell places a few metres apart at a small slope, so its best response can point
    at *where* the learner's heading changes differ from the expert's (what each scale gives is
    on the documentation's results page).
    """

    def __init__(self, forest=None, crash: str = "soft", temperature: float = 0.25, units: str = "unit"):
        from moma.envs.forest import Forest

        if crash not in CRASH_MODES:
            raise ConfigError(f"forest moments: crash must be one of {CRASH_MODES}, got {crash!r}")
        if temperature <= 0:
            raise ConfigError(f"forest moments: temperature must be positive, got {temperature}")
        if units not in FOREST_UNITS:
            raise ConfigError(f"forest moments: units must be one of {FOREST_UNITS}, got {units!r}")
        self.forest = forest if forest is not None else Forest.from_seed()
        self.crash, self.temperature, self.units = crash, float(temperature), units
        self.dim = 6
        self._centres = torch.as_tensor(self.forest.centres, dtype=torch.float32)
        self._radii = torch.as_tensor(self.forest.radii, dtype=torch.float32)

    def crash_indicator(self, obs: torch.Tensor, heading: torch.Tensor) -> torch.Tensor:
        """(n,) crash indicator at the proposed heading, by ``self.crash``."""
        x, y, bit = obs[:, 0], obs[:, 1], obs[:, 3]
        if self.crash == "bit":
            return bit.float()
        if self.crash == "hard":
            blocked = self.forest.blocked(x.detach().cpu().numpy(), y.detach().cpu().numpy(), heading.detach().cpu().numpy())
            return torch.as_tensor(np.asarray(blocked), dtype=obs.dtype, device=obs.device)
        from moma.envs.forest import STEP

        direction = torch.stack([torch.cos(heading), torch.sin(heading)], dim=-1)  # (n, 2)
        origin = torch.stack([x, y], dim=-1)
        points = torch.stack([origin + 0.5 * STEP * direction, origin + STEP * direction], dim=1)  # (n, 2, 2)
        d = ((points[:, :, None, :] - self._centres.to(obs)) ** 2).sum(-1).clamp_min(1e-9).sqrt()  # (n, 2, trees)
        inside = torch.sigmoid((self._radii.to(obs) - d) / self.temperature)
        return inside.amax(dim=(1, 2))

    def __call__(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        obs = obs.float()
        # the heading the drone flies: the env clips the action to [0, pi] (a linear policy head can
        # propose more; the clamp passes no gradient past the bounds, where the env ignores the excess)
        heading = action.reshape(len(action), -1)[:, 0].float().clamp(0.0, math.pi)
        theta = obs[:, 2]
        crash = self.crash_indicator(obs, heading)
        change = (heading - theta).abs()
        metres, radians = (100.0, math.pi) if self.units == "unit" else (1.0, 1.0)
        return torch.stack([crash, obs[:, 0] / metres, obs[:, 1] / metres, theta / radians, obs[:, 3], change], dim=-1)

    def __repr__(self) -> str:
        return f"ForestMoments(crash={self.crash!r}, temperature={self.temperature}, units={self.units!r})"


def default_moments(env_id: str, obs_dim: int, act_dim: int, forest_crash: str = "soft",
                    forest_units: str = "unit") -> MomentMap:
    """The moments moma uses for ``env_id``: the forest's for moma/Forest-v0, (s, a) otherwise."""
    if env_id == "moma/Forest-v0":
        return ForestMoments(crash=forest_crash, units=forest_units)
    return StateActionMoments(obs_dim, act_dim)
