"""Networks shared by the hierarchical agents, laid out as OGBench's (impls/utils/networks.py).

- φ([s; g]): MLP (LayerNorm after each hidden GELU) then length normalisation to norm √d;
- value: two MLP heads on [s; φ(s, g)] (LayerNorm), a target copy of the heads only;
- actors: MLP with GELU after every layer (no LayerNorm), a linear mean with a small
  initial scale, and a unit standard deviation (``const_std``).

Weights start as OGBench's: Glorot-uniform kernels (``variance_scaling(1, fan_avg,
uniform)``), zero biases, the actor's mean layer at scale 1e-2. GELU is the exact one
(flax defaults to the tanh approximation; the two differ by < 1e-3 and the tanh kernel
is 3x slower on this CPU).
"""

from __future__ import annotations

import math

import torch
from torch import nn

from models.encoders import MLP
from models.impala import ImpalaEncoder, build_impala


def ogbench_init(module: nn.Module) -> None:
    """Glorot-uniform weights and zero biases for every linear and convolutional layer (the Impala trunk's convs
    start Glorot-uniform too, ``impls/utils/encoders.py``); flax's LayerNorm epsilon (1e-6)."""
    for m in module.modules():
        if isinstance(m, (nn.Linear, nn.Conv2d)):
            nn.init.xavier_uniform_(m.weight)
            nn.init.zeros_(m.bias)
        elif isinstance(m, nn.LayerNorm):
            m.eps = 1e-6


def length_normalize(x: torch.Tensor) -> torch.Tensor:
    """x / ‖x‖ · √dim along the last axis (OGBench's LengthNormalize)."""
    return x / torch.linalg.vector_norm(x, dim=-1, keepdim=True) * math.sqrt(x.shape[-1])


class GoalRep(nn.Module):
    """φ(s, g) = LengthNormalize(MLP([s; g])): the subgoal representation."""

    def __init__(self, obs_dim: int, hidden: tuple[int, ...], rep_dim: int, layer_norm: bool = True):
        super().__init__()
        self.net = MLP(2 * obs_dim, hidden, rep_dim, layer_norm)

    def forward(self, s: torch.Tensor, g: torch.Tensor) -> torch.Tensor:
        """Length-normalised representation of each state-goal pair, (B, rep_dim)."""
        return length_normalize(self.net(torch.cat([s, g], dim=-1)))

    @torch.no_grad()
    def embed(self, s: torch.Tensor, g: torch.Tensor) -> torch.Tensor:
        """φ(s, g) without gradients (the interface of :class:`models.Method` for probe umap/neighbours)."""
        return self(s, g)


def image_trunk(cfg, frames: int) -> ImpalaEncoder | None:
    """The Impala trunk of a visual agent's config (``encoder``) on ``frames`` frames stacked on the channel axis
    (1: a state encoder, 2: [s; g]); None for a state agent."""
    if not cfg.get("encoder"):
        return None
    h, w, c = (int(v) for v in cfg["obs_shape"])
    return build_impala(cfg["encoder"], (h, w, frames * c))


class ImageGoalRep(GoalRep):
    """φ(s, g) = LengthNormalize(MLP(Impala([s; g]))) on uint8 frames stacked on the channel axis: OGBench's
    visual ``goal_rep_def`` (``impls/agents/hiql.py``: ``[encoder_module(), MLP(...), LengthNormalize()]``)."""

    def __init__(self, cfg, hidden: tuple[int, ...], rep_dim: int, layer_norm: bool = True):
        nn.Module.__init__(self)
        self.trunk = image_trunk(cfg, 2)
        self.net = MLP(self.trunk.out_dim, hidden, rep_dim, layer_norm)

    def forward(self, s: torch.Tensor, g: torch.Tensor) -> torch.Tensor:
        """Length-normalised representation of each frame pair, uint8 (B, H, W, C) each → (B, rep_dim)."""
        return length_normalize(self.net(self.trunk(torch.cat([s, g], dim=-1))))


def goal_rep_for(obs_dim: int, cfg, rep_dim: int) -> GoalRep:
    """φ of an agent's config: :class:`ImageGoalRep` for a visual one, else :class:`GoalRep` on states."""
    hidden = tuple(cfg["value_hidden"])
    if cfg.get("encoder"):
        return ImageGoalRep(cfg, hidden, rep_dim, cfg["layer_norm"])
    return GoalRep(obs_dim, hidden, rep_dim, cfg["layer_norm"])


def features(encoder: nn.Module | None, x: torch.Tensor) -> torch.Tensor:
    """``encoder(x)``, or ``x`` itself for a state network (no encoder)."""
    return x if encoder is None else encoder(x)


class ValueHeads(nn.Module):
    """Two value heads V_1, V_2 on [s; z] (OGBench's ensemble of two); for frames on [Impala(s); z], the state
    encoder part of the value network (OGBench's ``GCEncoder(state_encoder=encoder_module(), ...)``)."""

    def __init__(self, obs_dim: int, rep_dim: int, hidden: tuple[int, ...], layer_norm: bool = True,
                 state_encoder: ImpalaEncoder | None = None):
        super().__init__()
        self.state_encoder = state_encoder
        width = obs_dim if state_encoder is None else state_encoder.out_dim
        self.heads = nn.ModuleList([MLP(width + rep_dim, hidden, 1, layer_norm) for _ in range(2)])

    def forward(self, s: torch.Tensor, z: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(V_1, V_2), each (B,)."""
        x = torch.cat([features(self.state_encoder, s), z], dim=-1)
        return self.heads[0](x).squeeze(-1), self.heads[1](x).squeeze(-1)


class GaussianActor(nn.Module):
    """π(· | x) = N(mean(x), I) with OGBench's GCActor layout (constant unit std)."""

    def __init__(self, in_dim: int, hidden: tuple[int, ...], out_dim: int, final_scale: float = 1e-2,
                 encoder: ImpalaEncoder | None = None):
        super().__init__()
        self.encoder = encoder  # a visual high-level actor's trunk on [s; g] (OGBench: GCEncoder(concat_encoder=...))
        in_dim = in_dim if encoder is None else encoder.out_dim
        layers: list[nn.Module] = []
        d = in_dim
        for h in hidden:
            layers += [nn.Linear(d, h), nn.GELU()]
            d = h
        self.body = nn.Sequential(*layers)
        self.mean = nn.Linear(d, out_dim)
        self.final_scale = final_scale

    def reset_parameters(self) -> None:
        """OGBench init; call after :func:`ogbench_init` (the mean layer starts 10x smaller in gain)."""
        nn.init.xavier_uniform_(self.mean.weight, gain=math.sqrt(self.final_scale))
        nn.init.zeros_(self.mean.bias)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Mean of the action distribution, (B, out_dim)."""
        return self.mean(self.body(features(self.encoder, x)))

    @staticmethod
    def log_prob(mean: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        """log N(target; mean, I), summed over the last axis, (B,)."""
        d = mean.shape[-1]
        return -0.5 * ((target - mean) ** 2).sum(-1) - 0.5 * d * math.log(2 * math.pi)


def expectile_loss(adv: torch.Tensor, diff: torch.Tensor, expectile: float) -> torch.Tensor:
    """|κ - 1(adv < 0)| · diff², elementwise (OGBench: weight from ``adv``, squared error from ``diff``)."""
    weight = torch.where(adv >= 0, expectile, 1.0 - expectile)
    return weight * diff**2


def awr_weights(adv: torch.Tensor, alpha: float, clip: float = 100.0) -> torch.Tensor:
    """min(exp(α · A), clip): advantage-weighted regression weights."""
    return torch.clamp(torch.exp(adv * alpha), max=clip)


@torch.no_grad()
def soft_update(targets: list[torch.Tensor], online: list[torch.Tensor], tau: float) -> None:
    """θ_target ← (1 - τ) θ_target + τ θ for every pair, in two multi-tensor kernels.

    The same arithmetic, element by element, as ``tp.mul_(1 - τ).add_(p, alpha=τ)`` per tensor;
    used on a single agent's heads and on the stacked heads of a vectorised run alike.
    """
    torch._foreach_mul_(targets, 1.0 - tau)
    torch._foreach_add_(targets, online, alpha=tau)
