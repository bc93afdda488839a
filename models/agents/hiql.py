"""HIQL (Park et al. 2023) as in OGBench's ``impls/agents/hiql.py``, in PyTorch.

Value V(s, φ([s; g])) with two heads trained by OGBench's IVL expectile loss: the
advantage that picks the expectile weight comes from the target heads, the squared error
from each online head against its own target-head bootstrap. The target copy holds the
value heads only: in OGBench's flax module graph φ is one shared module, so the target
value reads the online φ (and passes it no gradient). High-level actor: AWR on the
subgoal representation φ([s; s_{t+subgoal}]) with advantage V(s_target, g) - V(s, g).
Low-level actor: AWR on a_t with advantage V(s', w) - V(s, w), input [s; φ([s; w])] with
φ frozen for state-based tasks (OGBench ``low_actor_rep_grad=False``).
"""

from __future__ import annotations

import copy

import torch

from models.agents.base import HierarchicalAgent
from models.agents.common import ValueHeads, awr_weights, expectile_loss, image_trunk, ogbench_init, soft_update


class HIQL(HierarchicalAgent):
    """HIQL, optionally co-trained with an auxiliary objective on its φ (HIQL+CARL, ablations)."""

    def __init__(self, obs_dim: int, action_dim: int, cfg: dict, window_len: int | None = None):
        super().__init__(obs_dim, action_dim, cfg, window_len)
        self.value = ValueHeads(obs_dim, int(cfg["rep_dim"]), tuple(cfg["value_hidden"]), cfg["layer_norm"],
                                state_encoder=image_trunk(cfg, 1))
        ogbench_init(self.value)
        self.target_value = copy.deepcopy(self.value)
        self.target_value.requires_grad_(False)

    def components(self) -> dict:
        """φ, the actors and the auxiliary heads (see the base class), plus the online value heads."""
        return dict(super().components(), value=self.value)

    def initialise(self, seed: int) -> None:
        """The base class's per-component init; the target heads start as a copy of the online ones."""
        super().initialise(seed)
        self.target_value.load_state_dict(self.value.state_dict())

    def v(self, s: torch.Tensor, g: torch.Tensor, target: bool = False) -> tuple[torch.Tensor, torch.Tensor]:
        """(V_1, V_2)(s, φ(s, g)) from the online or the target heads."""
        heads = self.target_value if target else self.value
        return heads(s, self.goal_rep(s, g))

    def value_loss(self, batch: dict) -> tuple[torch.Tensor, dict]:
        """OGBench's IVL value loss (sum of the two heads' expectile losses)."""
        gamma, kappa = self.cfg["discount"], self.cfg["expectile"]
        r, m = batch["rewards"], batch["masks"]
        z = self.goal_rep(batch["observations"], batch["value_goals"])  # online φ, shared with the target heads
        with torch.no_grad():
            nv1_t, nv2_t = self.v(batch["next_observations"], batch["value_goals"], target=True)
            q = r + gamma * m * torch.minimum(nv1_t, nv2_t)
            v1_t, v2_t = self.target_value(batch["observations"], z.detach())
            adv = q - (v1_t + v2_t) / 2
            q1, q2 = r + gamma * m * nv1_t, r + gamma * m * nv2_t
        v1, v2 = self.value(batch["observations"], z)
        loss = expectile_loss(adv, q1 - v1, kappa).mean() + expectile_loss(adv, q2 - v2, kappa).mean()
        v = (v1 + v2) / 2
        v = v.detach()
        return loss, {"value_loss": loss.detach(), "v_mean": v.mean(), "v_max": v.max(), "v_min": v.min()}

    @torch.no_grad()
    def advantage(self, s: torch.Tensor, s_next: torch.Tensor, g: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """V(s_next, g) - V(s, g), each V the mean of the two online heads; and φ(s, g)."""
        z = self.goal_rep(s, g)
        v1, v2 = self.value(s, z)
        nv1, nv2 = self.v(s_next, g)
        return (nv1 + nv2) / 2 - (v1 + v2) / 2, z

    def low_actor_loss(self, batch: dict) -> tuple[torch.Tensor, dict]:
        """AWR on a_t given [s; φ(s, w)], w = s_{t+subgoal} (clipped to the trajectory)."""
        adv, z = self.advantage(batch["observations"], batch["next_observations"], batch["low_goals"])
        loss, info = self.low_actor_bc(batch, awr_weights(adv, self.cfg["low_alpha"], self.cfg["adv_clip"]),
                                       bool(self.cfg["low_actor_rep_grad"]), z)
        return loss, dict(info, adv=adv.mean())  # adv: computed without gradient

    def high_actor_loss(self, batch: dict) -> tuple[torch.Tensor, dict]:
        """AWR on the subgoal representation φ(s, s_target) given [s; g]."""
        adv, _ = self.advantage(batch["observations"], batch["high_targets"], batch["high_goals"])
        loss, info = self.high_actor_bc(batch, awr_weights(adv, self.cfg["high_alpha"], self.cfg["adv_clip"]))
        return loss, dict(info, adv=adv.mean())  # adv: computed without gradient

    def agent_loss(self, batch: dict) -> tuple[torch.Tensor, dict]:
        """L_value + L_low + L_high."""
        info = {}
        total = 0.0
        for name, fn in (("value", self.value_loss), ("low", self.low_actor_loss), ("high", self.high_actor_loss)):
            loss, part = fn(batch)
            total = total + loss
            info.update({f"{name}_{k}": v for k, v in part.items()})
        return total, info

    @torch.no_grad()
    def update_target(self) -> None:
        """θ_target ← τ θ + (1 - τ) θ_target on the value heads."""
        soft_update(list(self.target_value.parameters()), list(self.value.parameters()), self.cfg["tau_target"])

    def target_pairs(self) -> list[tuple[str, str]]:
        """(online, target) parameter names of the soft-updated heads, for a vectorised run's update."""
        return [(f"value.{n}", f"target_value.{n}") for n, _ in self.value.named_parameters()]
