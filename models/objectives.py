"""The four objectives of the ablation study (paper Q3) and the random encoder.

| method             | target               | loss                                  |
|--------------------|----------------------|---------------------------------------|
| carl               | action window a_k    | InfoNCE, cosine score / τ             |
| single-action-carl | first action a_t     | InfoNCE, cosine score / τ             |
| multi-action-idm   | action window a_k    | ‖ξ(φ(s, g)) − a_k‖² (idm_reduction)   |
| single-action-idm  | first action a_t     | ‖ξ(φ(s, g)) − a_t‖²                   |
| random             | —                    | φ at initialisation, never trained    |

Every loss returns ``(loss, info)`` with ``info`` a dict of detached 0-d tensors: a
training step never waits for the device; the training loop converts them to floats
when it logs (probe.training.loop.fit).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from models import input_mask
from models.encoders import MLP, ActionEncoder, state_goal_encoder

TRAINED_METHODS = ("carl", "single-action-carl", "multi-action-idm", "single-action-idm")
METHODS = TRAINED_METHODS + ("random",)
IDM_REDUCTIONS = ("mean", "sum")  # of the IDM regression loss; see probe.config.defaults's ``idm_reduction``


def info_nce(phi: torch.Tensor, psi: torch.Tensor, temperature: float) -> tuple[torch.Tensor, dict]:
    """InfoNCE over the batch, positives on the diagonal, score ⟨φ/‖φ‖, ψ/‖ψ‖⟩ / τ (paper App. A).

    The normalised dot products are computed in fp32 also under bf16 autocast: in bf16 the
    logits near 1/τ are spaced about 0.06 apart, so ties inflate the accuracy and the train
    loss would not be comparable with the (fp32) validation loss.
    """
    with torch.autocast(phi.device.type, enabled=False):
        logits = F.normalize(phi.float(), dim=-1) @ F.normalize(psi.float(), dim=-1).T / temperature
    labels = torch.arange(len(logits), device=logits.device)
    loss = F.cross_entropy(logits, labels)
    with torch.no_grad():
        # diagonal ≥ row max rather than argmax: the same top-1 accuracy (up to exact
        # ties), but argmax over a 1024×1024 matrix costs ~10 % of a step (bench/RESULTS.md)
        accuracy = (logits.diagonal() >= logits.amax(dim=1)).float().mean()
        pos = logits.diagonal().mean() * temperature
    return loss, {"loss": loss.detach(), "accuracy": accuracy, "positive_cosine": pos}


class Method(nn.Module):
    """φ plus what its objective trains against: ψ (contrastive) or a regression head ξ."""

    def __init__(self, name: str, obs_dim: int, window_dim: int, cfg: dict):
        super().__init__()
        if name not in METHODS:
            raise ValueError(f"unknown method {name!r}")
        self.name = name
        self.single = name.startswith("single-action")
        self.contrastive = name.endswith("carl")
        self.temperature = float(cfg["temperature"])
        # Runs saved before the key existed were trained with "mean" (probe.training.runs.LATER_IDENTITY_DEFAULTS).
        self.idm_reduction = cfg.get("idm_reduction", "mean")
        if self.idm_reduction not in IDM_REDUCTIONS:
            raise ValueError(f"idm_reduction must be one of {IDM_REDUCTIONS}, got {self.idm_reduction!r}")
        self.phi = input_mask.install(state_goal_encoder(obs_dim, cfg), cfg)
        if name == "random":
            self.psi = self.head = None
        elif self.contrastive:
            self.psi = ActionEncoder(window_dim, tuple(cfg["psi_hidden"]), cfg["rep_dim"], cfg["layer_norm"])
            self.head = None
        else:
            self.psi = None
            self.head = MLP(cfg["rep_dim"], tuple(cfg["head_hidden"]), window_dim, cfg["layer_norm"])

    def loss(self, batch: dict) -> tuple[torch.Tensor, dict]:
        """Objective on a batch from :class:`probe.data.segments.SegmentBatcher`."""
        z = self.phi(batch["s"], batch["g"])
        if self.contrastive:
            return info_nce(z, self.psi(batch["a"]), self.temperature)
        if self.head is None:
            raise RuntimeError("the random encoder has no objective; it is never trained")
        if self.idm_reduction == "mean":  # mean over the batch and the window × action entries
            loss = F.mse_loss(self.head(z), batch["a"])
        else:  # "sum": the squared L2 norm of each sample's error, averaged over the batch
            loss = (self.head(z) - batch["a"]).square().sum(dim=-1).mean()
        return loss, {"loss": loss.detach()}

    @torch.no_grad()
    def embed(self, s: torch.Tensor, g: torch.Tensor) -> torch.Tensor:
        """φ(s, g) without gradients."""
        return self.phi(s, g)


def build_method(name: str, obs_dim: int, action_dim: int, cfg: dict, *, window_len: int) -> Method:
    """Build a method for observation/action sizes and a config (see probe.config.defaults).

    ``window_len``: actions per segment window, :attr:`probe.data.segments.SegmentIndex.window_len`
    of the index the method trains on (``probe.data.segments.window_len(k, stride)`` when a saved
    run is rebuilt without its data); single-action methods see the first action only.
    """
    window = 1 if name.startswith("single-action") else int(window_len)
    return Method(name, obs_dim, window * action_dim, cfg)
