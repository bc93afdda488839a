"""φ(s, g) and ψ(a_k): GELU MLPs as in the paper's table (App. B); φ on image frames puts OGBench's Impala trunk
before the MLP (:class:`ImageStateGoalEncoder`)."""

from __future__ import annotations

import torch
from torch import nn

from models.impala import build_impala


class MLP(nn.Sequential):
    """Linear → GELU → LayerNorm per hidden layer (OGBench's MLP layout), linear output."""

    def __init__(self, in_dim: int, hidden: tuple[int, ...], out_dim: int, layer_norm: bool = True):
        layers: list[nn.Module] = []
        d = in_dim
        for h in hidden:
            layers += [nn.Linear(d, h), nn.GELU()]
            if layer_norm:
                layers.append(nn.LayerNorm(h))
            d = h
        layers.append(nn.Linear(d, out_dim))
        super().__init__(*layers)


class StateGoalEncoder(nn.Module):
    """φ(s, g) = MLP([s; g])."""

    def __init__(self, obs_dim: int, hidden: tuple[int, ...], rep_dim: int, layer_norm: bool = True):
        super().__init__()
        self.net = MLP(2 * obs_dim, hidden, rep_dim, layer_norm)

    def forward(self, s: torch.Tensor, g: torch.Tensor) -> torch.Tensor:
        """Representation of each state-goal pair, (B, rep_dim)."""
        return self.net(torch.cat([s, g], dim=-1))


class ImageStateGoalEncoder(nn.Module):
    """φ(s, g) = MLP(Impala([s; g])) on uint8 frames, s and g stacked on the channel axis (C = 6), as OGBench's
    visual HIQL builds its goal representation (``impls/agents/hiql.py``: ``goal_rep_seq = [encoder_module(),
    MLP((*value_hidden_dims, rep_dim))]`` on the concatenated observation and goal)."""

    def __init__(self, encoder: str, obs_shape: tuple[int, ...], hidden: tuple[int, ...], rep_dim: int,
                 layer_norm: bool = True):
        super().__init__()
        h, w, c = (int(v) for v in obs_shape)
        self.obs_shape = (h, w, c)
        self.trunk = build_impala(encoder, (h, w, 2 * c))
        self.net = MLP(self.trunk.out_dim, hidden, rep_dim, layer_norm)

    def forward(self, s: torch.Tensor, g: torch.Tensor) -> torch.Tensor:
        """Representation of each frame pair, uint8 (B, H, W, C) each → (B, rep_dim)."""
        return self.net(self.trunk(torch.cat([s, g], dim=-1)))


def state_goal_encoder(obs_dim: int, cfg) -> nn.Module:
    """φ of a config: :class:`ImageStateGoalEncoder` when it names an image ``encoder`` (frames of ``obs_shape``),
    else :class:`StateGoalEncoder` on ``obs_dim``-wide states."""
    if cfg.get("encoder"):
        return ImageStateGoalEncoder(cfg["encoder"], tuple(cfg["obs_shape"]), tuple(cfg["phi_hidden"]),
                                     cfg["rep_dim"], cfg["layer_norm"])
    return StateGoalEncoder(obs_dim, tuple(cfg["phi_hidden"]), cfg["rep_dim"], cfg["layer_norm"])


class ActionEncoder(nn.Module):
    """ψ(a_k) = MLP(flattened action window)."""

    def __init__(self, in_dim: int, hidden: tuple[int, ...], rep_dim: int, layer_norm: bool = True):
        super().__init__()
        self.net = MLP(in_dim, hidden, rep_dim, layer_norm)

    def forward(self, a: torch.Tensor) -> torch.Tensor:
        """Representation of each (flattened) action window, (B, rep_dim)."""
        return self.net(a)
