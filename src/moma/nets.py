"""Small networks shared by every algorithm (the paper: 256 x 2 ReLU for continuous control,
64 x 64 for discrete tasks), and networks stacked along a leading axis:

- ``mlp``: an ``nn.Sequential`` of Linear layers;
- ``StackedMLP``: S independent trainable MLPs as stacked tensors (the offline learners' S seeds);
- ``stack_mlps`` / ``stacked_mlp``: K frozen ``mlp`` s evaluated in one ``baddbmm`` per layer
  (DAeQuIL's discriminators of every round);
- ``resolve_device``: what ``device="auto" | "cpu" | "cuda"`` means for every learner, and
  ``place``, which moves a stacked core to its device.

Networks are initialised on the CPU from CPU generators whatever the device, so a seed gives the
same initial weights on every device; minibatch indices and noise are drawn on the CPU too, and
only the arithmetic moves.
"""

from __future__ import annotations

import math
from typing import Any, Callable, Sequence

import torch
from torch import nn

from moma.errors import ConfigError

ACTIVATIONS = {"relu": nn.ReLU, "tanh": nn.Tanh, "elu": nn.ELU}
FUNCTIONS: dict[str, Callable[[torch.Tensor], torch.Tensor]] = {"relu": torch.relu, "tanh": torch.tanh, "elu": torch.nn.functional.elu}


def mlp(in_dim: int, out_dim: int, hidden: Sequence[int] = (256, 256), activation: str = "relu") -> nn.Sequential:
    """Linear layers with ``activation`` between them and none after the last."""
    if activation not in ACTIVATIONS:
        raise ValueError(f"activation must be one of {sorted(ACTIVATIONS)}, got {activation!r}")
    layers: list[nn.Module] = []
    sizes = [in_dim, *hidden]
    for a, b in zip(sizes[:-1], sizes[1:]):
        layers += [nn.Linear(a, b), ACTIVATIONS[activation]()]
    layers.append(nn.Linear(sizes[-1], out_dim))
    return nn.Sequential(*layers)


DEVICES = ("auto", "cpu", "cuda")


def resolve_device(device: Any = "cpu", who: str = "device", types: Sequence[str] = ("cpu", "cuda")) -> torch.device:
    """``"auto"`` (CUDA when this torch has a CUDA device, else the CPU: SB3's meaning), ``"cpu"``,
    ``"cuda"`` or ``"cuda:N"`` (or a ``torch.device``) as a ``torch.device``; a ``ConfigError`` in
    one line for CUDA where there is none, and for anything else. ``types``: the device types
    ``who`` can run on (``"auto"`` picks CUDA only when it is one of them)."""
    if isinstance(device, torch.device):
        device = str(device)
    if not isinstance(device, str) or not (device in DEVICES or device.startswith("cuda:")):
        raise ConfigError(f"{who}: device must be one of {', '.join(DEVICES)} (or 'cuda:N'), got {device!r}")
    if device == "auto":
        return torch.device("cuda" if "cuda" in types and torch.cuda.is_available() else "cpu")
    if device.startswith("cuda") and "cuda" not in types:
        raise ConfigError(f"{who}: runs on the CPU only (its updates are small and per round); use device='cpu' or 'auto'")
    if device.startswith("cuda"):
        if not torch.cuda.is_available():
            built = f"built with CUDA {torch.version.cuda}" if torch.version.cuda else "a CPU-only build"
            raise ConfigError(f"{who}: device {device!r} asked for, but torch {torch.__version__} ({built}) sees no CUDA "
                              "device; use device='cpu' (or 'auto', which falls back to the CPU)")
        try:
            index = int(device.partition(":")[2] or 0)
        except ValueError:
            raise ConfigError(f"{who}: device {device!r} is not 'cuda' or 'cuda:N'") from None
        if not 0 <= index < torch.cuda.device_count():
            raise ConfigError(f"{who}: device {device!r}: this machine has {torch.cuda.device_count()} CUDA device(s)")
    return torch.device(device)


def place(core: Any, device: torch.device) -> Any:
    """Move a stacked core (an offline learner's ``Stack``) to ``device``, in place; returns it.

    Every tensor it holds, directly or in a list, a ``StackedMLP`` or its data (``OfflineData``),
    moves, once (a tensor held in two places is one tensor after). Trainable tensors stay leaves
    that require a gradient, and its optimisers, which have taken no step yet, are pointed at the
    moved ones. Its ``StackedRandomness`` keeps drawing on the CPU and hands its draws over to
    ``device``. On the CPU nothing moves.
    """
    device = torch.device(device)
    if device.type == "cpu":
        return core
    moved: dict[int, torch.Tensor] = {}

    def tensor(t: torch.Tensor) -> torch.Tensor:
        if id(t) not in moved:
            moved[id(t)] = t.detach().to(device).requires_grad_(t.requires_grad) if t.is_leaf else t.to(device)
        return moved[id(t)]

    def move(value: Any) -> Any:
        if isinstance(value, torch.Tensor):
            return tensor(value)
        if isinstance(value, list):
            return [move(v) for v in value]
        if isinstance(value, StackedMLP):
            value.weights, value.biases = move(value.weights), move(value.biases)
        elif hasattr(value, "generators") and hasattr(value, "draw"):  # StackedRandomness
            value.device = device
        elif getattr(type(value), "__dataclass_fields__", None) and hasattr(value, "obs"):  # OfflineData
            for key, item in vars(value).items():
                if isinstance(item, torch.Tensor):
                    setattr(value, key, item.to(device))
        return value

    optimisers = [v for v in vars(core).values() if isinstance(v, torch.optim.Optimizer)]
    for key, value in list(vars(core).items()):
        if not isinstance(value, torch.optim.Optimizer):
            setattr(core, key, move(value))
    for opt in optimisers:
        if opt.state:
            raise ValueError("place: an optimiser that has taken steps cannot be moved this way")
        for group in opt.param_groups:
            group["params"] = [tensor(p) for p in group["params"]]
    core.device = device
    return core


def linear_layers(module: nn.Module) -> list[nn.Linear]:
    return [m for m in module.modules() if isinstance(m, nn.Linear)]


@torch.no_grad()
def copy_params(target: nn.Module, source: nn.Module) -> None:
    for t, s in zip(target.parameters(), source.parameters()):
        t.copy_(s)


# -- stacked networks ----------------------------------------------------------------------------


def generator(seed: int) -> torch.Generator:
    g = torch.Generator()
    g.manual_seed(int(seed))
    return g


class StackedMLP:
    """S independent MLPs as stacked tensors: weights (S, out, in), biases (S, out).

    ``sizes`` = (in, hidden..., out). ``init``: "orthogonal" (the released AdVIL and ValueDICE
    codes: orthogonal weights, gain 1) or "torch" (``nn.Linear``'s default); biases start as
    ``nn.Linear``'s (uniform in +-1/sqrt(fan_in)), or at zero with ``zero_bias``. Network k is
    initialised from ``generators[k]`` layer by layer, exactly as a stack of one would be.
    """

    #: a stack of one uses 2-D matrix products (faster; equal to the batched path up to rounding)
    plain_single = True

    def __init__(
        self,
        sizes: Sequence[int],
        generators: Sequence[torch.Generator],
        init: str = "orthogonal",
        activation: str = "relu",
        last_bias: bool = True,
        zero_bias: bool = False,
    ):
        if init not in ("orthogonal", "torch"):
            raise ConfigError(f"init must be 'orthogonal' or 'torch', got {init!r}")
        if activation not in ("relu", "tanh"):
            raise ConfigError(f"activation must be 'relu' or 'tanh', got {activation!r}")
        self.sizes = tuple(int(s) for s in sizes)
        self.activation = activation
        self.n_stack = len(generators)
        n_layers = len(self.sizes) - 1
        weights = [torch.empty(self.n_stack, o, i) for i, o in zip(self.sizes[:-1], self.sizes[1:])]
        biases: list[torch.Tensor | None] = [
            torch.zeros(self.n_stack, o) if (l < n_layers - 1 or last_bias) else None
            for l, o in enumerate(self.sizes[1:])
        ]
        with torch.no_grad():
            for k, g in enumerate(generators):
                for w, b in zip(weights, biases):
                    fan_in = w.shape[2]
                    if init == "orthogonal":
                        torch.nn.init.orthogonal_(w[k], gain=1.0, generator=g)
                    else:  # nn.Linear: kaiming_uniform(a=sqrt(5)) = U(-1/sqrt(fan_in), 1/sqrt(fan_in))
                        w[k].uniform_(-1 / math.sqrt(fan_in), 1 / math.sqrt(fan_in), generator=g)
                    if b is not None and not zero_bias:
                        b[k].uniform_(-1 / math.sqrt(fan_in), 1 / math.sqrt(fan_in), generator=g)
        self.weights = [w.requires_grad_(True) for w in weights]
        self.biases = [b.requires_grad_(True) if b is not None else None for b in biases]

    def parameters(self) -> list[torch.Tensor]:
        return [p for pair in zip(self.weights, self.biases) for p in pair if p is not None]

    def __call__(self, x: torch.Tensor) -> torch.Tensor:
        """x: (S, B, in) -> (S, B, out)."""
        act = torch.relu if self.activation == "relu" else torch.tanh
        last = len(self.weights) - 1
        if self.n_stack == 1 and self.plain_single:  # plain matrix products: less overhead than bmm
            # views, not x[0] / w[0]: a view's backward is a view, a select's allocates and fills
            h = x.view(x.shape[1:])
            for i, (w, b) in enumerate(zip(self.weights, self.biases)):
                wt = w.view(w.shape[1:]).t()
                h = torch.addmm(b.view(b.shape[1:]), h, wt) if b is not None else h @ wt
                if i < last:
                    h = act(h)
            return h.view(1, *h.shape)
        h = x
        for i, (w, b) in enumerate(zip(self.weights, self.biases)):
            h = torch.baddbmm(b.unsqueeze(1), h, w.transpose(1, 2)) if b is not None else torch.bmm(h, w.transpose(1, 2))
            if i < last:
                h = act(h)
        return h

    def mse_grads(self, x: torch.Tensor, target: torch.Tensor) -> tuple[torch.Tensor, list[torch.Tensor]]:
        """(S,) MSE losses of the networks' outputs on x (S, B, in) against target (S, B, out),
        and their gradients in ``parameters()`` order, by the hand-written backward of
        ``moma.game.offline.relu_mlp_mse_grads`` (ReLU networks with every bias)."""
        from moma.game.offline import relu_mlp_mse_grads

        if self.activation != "relu" or any(b is None for b in self.biases):
            raise ConfigError("mse_grads needs a ReLU network with every bias")
        if self.n_stack == 1 and self.plain_single:
            loss, grads = relu_mlp_mse_grads([w.detach().view(w.shape[1:]) for w in self.weights],
                                             [b.detach().view(b.shape[1:]) for b in self.biases],
                                             x.view(x.shape[1:]), target.view(target.shape[1:]))
            return loss.view(1), [g.view(1, *g.shape) for g in grads]
        return relu_mlp_mse_grads([w.detach() for w in self.weights], [b.detach() for b in self.biases], x, target)

    def input_gradient(self, x: torch.Tensor) -> torch.Tensor:
        """d net(x) / d x for a one-output network, with a graph to the weights (x: (S, B, in))."""
        if self.activation == "relu":
            from moma.game.penalties import relu_mlp_input_gradient

            if self.n_stack == 1 and self.plain_single:
                g = relu_mlp_input_gradient([w.view(w.shape[1:]) for w in self.weights],
                                            [None if b is None else b.view(b.shape[1:]) for b in self.biases], x.view(x.shape[1:]))
                return g.view(1, *g.shape)
            return relu_mlp_input_gradient(self.weights, self.biases, x)
        x = x.detach().requires_grad_(True)
        (g,) = torch.autograd.grad(self(x).sum(), x, create_graph=True)
        return g

    def state_dict(self) -> dict[str, Any]:
        return {"weights": [w.detach().clone() for w in self.weights],
                "biases": [None if b is None else b.detach().clone() for b in self.biases]}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        with torch.no_grad():
            for w, s in zip(self.weights, state["weights"]):
                w.copy_(s)
            for b, s in zip(self.biases, state["biases"]):
                if b is not None:
                    b.copy_(s)

    def copy_to(self, k: int, net: torch.nn.Sequential, rows: slice | None = None) -> None:
        """Copy network k's weights into ``net`` (``moma.nets.mlp`` layout); ``rows`` selects
        output units of the last layer (ValueDICE's actor keeps its mean, drops its log-std)."""
        linears = [m for m in net if isinstance(m, torch.nn.Linear)]
        with torch.no_grad():
            for i, (lin, w, b) in enumerate(zip(linears, self.weights, self.biases)):
                sel = rows if (rows is not None and i == len(linears) - 1) else slice(None)
                lin.weight.copy_(w[k][sel])
                if b is not None:
                    lin.bias.copy_(b[k][sel])
                elif lin.bias is not None:
                    lin.bias.zero_()


# -- the rounds' discriminators, stacked -------------------------------------------------------------

def stack_mlps(nets: Sequence[nn.Sequential]) -> list[tuple[torch.Tensor, torch.Tensor]]:
    """Stack the Linear layers of same-shaped MLPs: per layer (W (K, in, out), b (K, 1, out)), detached."""
    if not nets:
        raise ValueError("stack_mlps needs at least one network")
    per_net = [[m for m in net.modules() if isinstance(m, nn.Linear)] for net in nets]
    layers = []
    for k in range(len(per_net[0])):
        w = torch.stack([layers_[k].weight.detach().T for layers_ in per_net])
        b = torch.stack([layers_[k].bias.detach()[None] for layers_ in per_net])
        layers.append((w, b))
    return layers


def stacked_mlp(layers: Sequence[tuple[torch.Tensor, torch.Tensor]], x: torch.Tensor, activation: str = "relu") -> torch.Tensor:
    """Evaluate K stacked MLPs, net k on x[k]: x (K, batch, in) -> (K, batch, out)."""
    act = FUNCTIONS[activation]
    for i, (w, b) in enumerate(layers):
        x = torch.baddbmm(b, x, w)
        if i < len(layers) - 1:
            x = act(x)
    return x
