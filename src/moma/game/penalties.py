"""Regularisers shared by the adversarial algorithms, as pure functions of tensors.

Each returns ``(loss, metrics)`` where ``metrics`` is a dict of floats-to-be (detached tensors).
"""

from __future__ import annotations

from typing import Callable

import torch
from torch import nn


def gradient_penalty(
    f: Callable[[torch.Tensor], torch.Tensor],
    points: torch.Tensor,
    target: float,
    weight: float,
) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """weight * E[(||grad_x f(x)|| - target)^2] at ``points`` (batch, dim).

    With target 0 this penalises the gradient norm itself, as DAeQuIL does (Tables 12 and 14);
    with a positive target it is WGAN-GP's two-sided penalty, as AdVIL uses (Table 11: 0.4, 10).
    ``create_graph=True`` so the penalty's own gradient reaches f's parameters.
    """
    points = points.detach().requires_grad_(True)
    out = f(points)
    (grad,) = torch.autograd.grad(out.sum(), points, create_graph=True)
    norm = grad.flatten(1).norm(dim=1)
    loss = weight * ((norm - target) ** 2).mean()
    return loss, {"grad_norm": norm.mean().detach(), "gradient_penalty": loss.detach()}


def interpolate(a: torch.Tensor, b: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
    """Uniform random points on the segments between rows of ``a`` and ``b`` (batch, dim)."""
    eps = torch.rand(a.shape[0], 1, generator=generator, device=a.device, dtype=a.dtype)
    return eps * a + (1 - eps) * b


def orthogonal_regularizer(module: nn.Module, weight: float) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """weight * sum over hidden Linear layers of ||W W^T - I||_F^2 (off-diagonal: Brock et al. 2018).

    BigGAN's form, used by ValueDICE's and AdVIL's released code: only the off-diagonal entries of
    W W^T are penalised, so rows are pushed towards orthogonality without fixing their norms. The
    last layer is left out, as in those implementations.
    """
    linears = [m for m in module.modules() if isinstance(m, nn.Linear)][:-1]
    total = torch.zeros((), device=next(module.parameters()).device)
    for layer in linears:
        w = layer.weight
        gram = w @ w.T
        off_diagonal = gram * (1 - torch.eye(gram.shape[0], device=gram.device, dtype=gram.dtype))
        total = total + (off_diagonal**2).sum()
    loss = weight * total
    return loss, {"orthogonal_regularizer": loss.detach()}
