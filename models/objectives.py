"""The four objectives of the ablation study (paper Q3) and the random encoder.

| method             | target               | loss                                  |
|--------------------|----------------------|---------------------------------------|
| carl               | action window a_k    | InfoNCE, cosine score / τ             |
| single-action-carl | first action a_t     | InfoNCE, cosine score / τ             |
| multi-action-idm   | action window a_k    | ‖ξ(φ(s, g)) − a_k‖² (mean over dims)  |
| single-action-idm  | first action a_t     | ‖ξ(φ(s, g)) − a_t‖²                   |
| random             | —                    | φ at initialisation, never trained    |

Every loss returns ``(loss, info)`` with ``info`` a dict of floats.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from models.encoders import MLP, ActionEncoder, StateGoalEncoder

TRAINED_METHODS = ("carl", "single-action-carl", "multi-action-idm", "single-action-idm")
METHODS = TRAINED_METHODS + ("random",)


def info_nce(phi: torch.Tensor, psi: torch.Tensor, tau: float) -> tuple[torch.Tensor, dict]:
    """InfoNCE over the batch, positives on the diagonal, score ⟨φ/‖φ‖, ψ/‖ψ‖⟩ / τ (paper App. A)."""
    logits = F.normalize(phi, dim=-1) @ F.normalize(psi, dim=-1).T / tau
    labels = torch.arange(len(logits), device=logits.device)
    loss = F.cross_entropy(logits, labels)
    with torch.no_grad():
        # diagonal ≥ row max rather than argmax: the same top-1 accuracy (up to exact
        # ties), but argmax over a 1024×1024 matrix costs ~10 % of a step (bench/RESULTS.md)
        accuracy = (logits.diagonal() >= logits.amax(dim=1)).float().mean()
        pos = logits.diagonal().mean() * tau
    return loss, {"loss": loss.item(), "accuracy": accuracy.item(), "positive_cosine": pos.item()}


class Method(nn.Module):
    """φ plus what its objective trains against: ψ (contrastive) or a regression head ξ."""

    def __init__(self, name: str, obs_dim: int, window_dim: int, cfg: dict):
        super().__init__()
        if name not in METHODS:
            raise ValueError(f"unknown method {name!r}")
        self.name = name
        self.single = name.startswith("single-action")
        self.contrastive = name.endswith("carl")
        self.tau = float(cfg["tau"])
        self.phi = StateGoalEncoder(obs_dim, tuple(cfg["phi_hidden"]), cfg["rep_dim"], cfg["layer_norm"])
        if name == "random":
            self.psi = self.head = None
        elif self.contrastive:
            self.psi = ActionEncoder(window_dim, tuple(cfg["psi_hidden"]), cfg["rep_dim"], cfg["layer_norm"])
            self.head = None
        else:
            self.psi = None
            self.head = MLP(cfg["rep_dim"], tuple(cfg["head_hidden"]), window_dim, cfg["layer_norm"])

    def loss(self, batch: dict) -> tuple[torch.Tensor, dict]:
        """Objective on a batch from :class:`probe.segments.SegmentBatcher`."""
        z = self.phi(batch["s"], batch["g"])
        if self.contrastive:
            return info_nce(z, self.psi(batch["a"]), self.tau)
        if self.head is None:
            raise RuntimeError("the random encoder has no objective; it is never trained")
        loss = F.mse_loss(self.head(z), batch["a"])
        return loss, {"loss": loss.item()}

    @torch.no_grad()
    def embed(self, s: torch.Tensor, g: torch.Tensor) -> torch.Tensor:
        """φ(s, g) without gradients."""
        return self.phi(s, g)


def build_method(name: str, obs_dim: int, action_dim: int, cfg: dict) -> Method:
    """Build a method for observation/action sizes and a config (see probe.config)."""
    window = 1 if name.startswith("single-action") else cfg["k"] // cfg["stride"]
    return Method(name, obs_dim, window * action_dim, cfg)
