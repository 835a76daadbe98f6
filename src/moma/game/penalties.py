"""Regularisers shared by the adversarial algorithms, as pure functions of tensors.

Each returns ``(loss, metrics)`` where ``metrics`` is a dict of floats-to-be (detached tensors).
"""

from __future__ import annotations

from typing import Callable, Sequence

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


def orthogonal_regularizer(
    module: nn.Module, weight: float, *, gram: str = "rows", include_last: bool = False
) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """weight * sum over Linear layers of the squared off-diagonal entries of a Gram matrix.

    BigGAN's form (Brock et al. 2018), used by ValueDICE's and AdVIL's released code: only the
    off-diagonal entries are penalised, so rows (or columns) are pushed towards orthogonality
    without fixing their norms. By default the Gram matrix is W W^T (rows, torch's (out, in)
    layout) and the last layer is left out. The released codes differ: ValueDICE's Keras code
    uses kernel^T kernel = W W^T over every Dense layer (``include_last=True``); AdVIL's PyTorch
    code uses W^T W over every weight (``gram="columns", include_last=True``).
    """
    linears = [m for m in module.modules() if isinstance(m, nn.Linear)]
    if not include_last:
        linears = linears[:-1]
    if not linears:
        total = torch.zeros((), device=next(module.parameters()).device)
        return weight * total, {"orthogonal_regularizer": total.detach()}
    return orthogonal_penalty([layer.weight for layer in linears], weight, gram=gram)


def orthogonal_penalty(
    weights: Sequence[torch.Tensor], weight: float, *, gram: str = "rows"
) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """The same penalty on weight tensors: each (out, in), or stacked (S, out, in) for S
    independent networks, in which case the loss has shape (S,) (one value per network).

    gram: "rows" for W W^T, "columns" for W^T W.
    """
    if gram not in ("rows", "columns"):
        raise ValueError(f"gram must be 'rows' or 'columns', got {gram!r}")
    total = None
    for w in weights:
        g = w @ w.transpose(-1, -2) if gram == "rows" else w.transpose(-1, -2) @ w
        n = g.shape[-1]
        off_diagonal = g * (1 - torch.eye(n, device=g.device, dtype=g.dtype))
        term = (off_diagonal**2).sum(dim=(-2, -1))
        total = term if total is None else total + term
    loss = weight * total
    return loss, {"orthogonal_regularizer": loss.detach()}


def relu_mlp_input_gradient(
    weights: Sequence[torch.Tensor], biases: Sequence[torch.Tensor | None], x: torch.Tensor
) -> torch.Tensor:
    """d f(x) / d x for a ReLU MLP f with one output, written out (x: (..., B, in)).

    f(x) = w_L (relu(W_{L-1} ... relu(W_1 x + b_1) ...)) + b_L. The ReLU masks are computed
    without a graph (their derivative is zero almost everywhere), then the gradient
    ``((m_{L-1} * w_L) W_{L-1} * ... * m_1) W_1`` is built from the weights, so the penalty's own
    gradient reaches the weights through plain matrix products. Same value as
    ``torch.autograd.grad(f(x).sum(), x, create_graph=True)``, without the double-backward
    through the forward pass that autograd would do (and that only ever carries zeros back
    through the ReLUs). Weights are (out, in) or stacked (S, out, in) with x (S, B, in).
    """
    masks = []
    with torch.no_grad():
        h = x
        for w, b in zip(weights[:-1], biases[:-1]):
            h = h @ w.transpose(-1, -2)
            if b is not None:
                h = h + b.unsqueeze(-2)
            h = h.clamp_min_(0.0)
            masks.append(h > 0)
    w_last = weights[-1]  # (1, hidden) or (S, 1, hidden)
    g = masks[-1] * w_last  # (..., B, hidden): broadcasts the single output row
    for i in range(len(weights) - 2, -1, -1):
        g = g @ weights[i]  # (..., B, in_i)
        if i > 0:
            g = g * masks[i - 1]
    return g


def gradient_norm_penalty(
    grad: torch.Tensor, target: float, weight: float, eps: float = 1e-12
) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """weight * mean over the batch of (sqrt(||g||^2 + eps) - target)^2 for gradients g (..., B, d).

    The penalty of ``gradient_penalty`` from gradients already computed (for instance by
    ``relu_mlp_input_gradient``); ``eps`` keeps the square root differentiable at zero, as
    AdVIL's released code does. Leading dimensions are kept: stacked (S, B, d) gives (S,).
    """
    norm = torch.sqrt((grad**2).sum(-1) + eps)
    loss = weight * ((norm - target) ** 2).mean(-1)
    return loss, {"grad_norm": norm.mean(-1).detach(), "gradient_penalty": loss.detach()}
