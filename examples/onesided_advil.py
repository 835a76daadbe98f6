"""A variant of moma in a file of its own: AdVIL whose critic pays a one-sided gradient penalty.

AdVIL's critic pays weight x (||grad f|| - target)^2 on interpolates (Table 11), which also pushes
small gradients up to the target; the one-sided penalty (Gulrajani et al.'s alternative) charges
only the norms above it. Register it and it trains, saves, loads and resumes as AdVIL does::

    import moma
    from onesided_advil import OneSidedAdVIL

    moma.register_learner("advil-onesided", OneSidedAdVIL)   # moma train advil-onesided ... works

docs/extending.md shows this code; tests/test_extending.py trains it from ``moma train``.
"""

import torch

from moma.algorithms.advil import AdVIL, AdVILStack


class OneSidedStack(AdVILStack):
    """AdVIL's core with a one-sided critic penalty: only gradient norms above the target cost."""

    def critic_penalty(self, points, target, weight):
        norm = torch.sqrt((self.f.input_gradient(points) ** 2).sum(-1) + 1e-12)  # (S, B)
        loss = weight * (torch.relu(norm - target) ** 2).mean(-1)
        return loss, {"grad_norm": norm.mean(-1).detach(), "gradient_penalty": loss.detach()}


class OneSidedAdVIL(AdVIL):
    """AdVIL whose critic pays only for gradient norms above the target."""

    name = "advil-onesided"
    Stack = OneSidedStack
