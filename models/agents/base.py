"""What HIQL and HGCBC share: φ, the two actors, the auxiliary objective, acting.

The auxiliary objective (CARL or an ablation) is a :class:`models.Method` whose φ is the
agent's own subgoal representation, so ``Method.loss`` trains the shared φ. The total
loss is ``(1 - λ_aux) · L_agent + λ_aux · L_aux`` (paper App. A, "Auxiliary Loss Weighting").
Every loss returns ``(loss, info)`` with ``info`` a dict of detached 0-d tensors (no host
sync inside a training step; the training loop converts them when it logs).
"""

from __future__ import annotations

import hashlib

import torch
from torch import nn

from models.agents.common import (
    GaussianActor,
    GoalRep,
    features,
    goal_rep_for,
    image_trunk,
    length_normalize,
    ogbench_init,
)
from models.objectives import build_method


def component_seed(seed: int, name: str) -> int:
    """A torch seed for one named network of a run with ``seed`` (stable across versions and platforms)."""
    return int.from_bytes(hashlib.sha256(f"{int(seed)}/{name}".encode()).digest()[:8], "little") & (2**63 - 1)


def weighted_bc(mean: torch.Tensor, target: torch.Tensor, weights: torch.Tensor | None) -> tuple[torch.Tensor, dict]:
    """-mean(w · log N(target | mean, unit std)) (w = 1 when ``weights`` is None), with its info dict."""
    log_prob = GaussianActor.log_prob(mean, target)
    w = torch.ones_like(log_prob) if weights is None else weights
    loss = -(w * log_prob).mean()
    return loss, {"actor_loss": loss.detach(), "bc_log_prob": log_prob.detach().mean(),
                  "mse": ((mean - target) ** 2).detach().mean()}


class HierarchicalAgent(nn.Module):
    """φ(s, g), high-level actor π^h(z | s, g), low-level actor π^ℓ(a | s, z), optional auxiliary Method."""

    def __init__(self, obs_dim: int, action_dim: int, cfg: dict, window_len: int | None = None):
        super().__init__()
        self.cfg = dict(cfg)
        self.obs_dim, self.action_dim = obs_dim, action_dim
        rep = int(cfg["rep_dim"])
        self.goal_rep = goal_rep_for(obs_dim, cfg, rep)
        # frames: OGBench's visual HIQL gives the high actor a trunk on [s; g] and the low actor one on s
        self.high_actor = GaussianActor(2 * obs_dim, tuple(cfg["actor_hidden"]), rep, encoder=image_trunk(cfg, 2))
        self.low_state = image_trunk(cfg, 1)
        width = obs_dim if self.low_state is None else self.low_state.out_dim
        self.low_actor = GaussianActor(width + rep, tuple(cfg["actor_hidden"]), action_dim)
        self.aux_name = cfg.get("aux")
        self.lambda_aux = float(cfg.get("lambda_aux", 0.0)) if self.aux_name else 0.0
        self.aux = None
        if self.aux_name:
            if window_len is None:
                raise ValueError(f"an agent with an auxiliary objective ({self.aux_name}) needs window_len, the "
                                 "actions per segment window")
            aux_cfg = dict(cfg, phi_hidden=tuple(cfg["value_hidden"]))
            self.aux = build_method(self.aux_name, obs_dim, action_dim, aux_cfg, window_len=window_len)
            del self.aux.phi  # replaced by the shared φ below (one set of weights)
        ogbench_init(self)
        self.high_actor.reset_parameters()
        self.low_actor.reset_parameters()
        if self.aux is not None:
            self.aux.phi = self.goal_rep

    def components(self) -> dict[str, nn.Module]:
        """The separately initialised networks, by name (the auxiliary objective's own heads
        without the shared φ). Subclasses add theirs (HIQL: the value heads)."""
        parts = {"goal_rep": self.goal_rep, "high_actor": self.high_actor, "low_actor": self.low_actor}
        if self.low_state is not None:
            parts["low_state"] = self.low_state
        if self.aux is not None:
            parts.update({f"aux_{n}": m for n, m in self.aux.named_children() if n != "phi" and m is not None})
        return parts

    def initialise(self, seed: int) -> None:
        """OGBench's init for every component, each from its own generator seeded by (seed, name).

        Common random numbers for paired comparisons: two agents built with the same seed start
        from the same weights in every network they share with the same shape (HIQL and
        HIQL+CARL at one rep_dim: φ, both actors, the value heads), whatever else either has.
        """
        for name, module in self.components().items():
            with torch.random.fork_rng(devices=[]):
                torch.manual_seed(component_seed(seed, name))
                ogbench_init(module)
                if isinstance(module, GaussianActor):
                    module.reset_parameters()

    @property
    def single(self) -> bool:
        """Whether the auxiliary objective sees only the first action a_t."""
        return self.aux is not None and self.aux.single

    @property
    def encoder(self) -> GoalRep:
        """The subgoal representation φ, with ``embed(s, g)`` (for probe umap/neighbours)."""
        return self.goal_rep

    def aux_loss(self, batch: dict) -> tuple[torch.Tensor, dict]:
        """The auxiliary objective on the segment part of the batch (``s``, ``g``, ``a``).

        The segment starts are the batch's own unless it carries ``aux_observations`` (segments
        drawn from another dataset, as the five-rooms experiment's CARL encoder on all rooms).
        """
        s = batch.get("aux_observations", batch["observations"])
        return self.aux.loss({"s": s, "g": batch["aux_goals"], "a": batch["aux_actions"]})

    def agent_loss(self, batch: dict) -> tuple[torch.Tensor, dict]:
        """The agent's own loss (value + actors); subclasses define it."""
        raise NotImplementedError

    def loss(self, batch: dict) -> tuple[torch.Tensor, dict]:
        """(1 - λ_aux) · L_agent + λ_aux · L_aux; ``info['loss']`` is the total."""
        loss, info = self.agent_loss(batch)
        info["agent_loss"] = loss.detach()
        if self.aux is not None:
            aux, aux_info = self.aux_loss(batch)
            info.update({f"aux_{k}": v for k, v in aux_info.items()})
            loss = (1.0 - self.lambda_aux) * loss + self.lambda_aux * aux
        info["loss"] = loss.detach()
        return loss, info

    def update_target(self) -> None:
        """Soft target update after each optimiser step (no-op without a target network)."""

    def target_pairs(self) -> list[tuple[str, str]]:
        """(online, target) parameter names that :meth:`update_target` soft-updates (none here)."""
        return []

    @torch.no_grad()
    def act(self, obs: torch.Tensor, goal: torch.Tensor, temperature: float = 0.0,
            generator: torch.Generator | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """Actions (clipped to [-1, 1]) and the proposed subgoal representations.

        As OGBench's ``sample_actions``: sample z ~ π^h(s, g) with std ``temperature``,
        length-normalise it, then a ~ π^ℓ(s, z) with std ``temperature``. The evaluation
        default, temperature 0, takes both means. The noise is drawn on ``generator``'s
        device (on the model's without one) and added on the model's device.
        """
        def noise(x: torch.Tensor) -> torch.Tensor:
            device = generator.device if generator is not None else x.device
            return torch.randn(x.shape, generator=generator, dtype=x.dtype, device=device).to(x.device)

        z = self.high_actor(self.high_actor_input(obs, goal))
        if temperature > 0:
            z = z + temperature * noise(z)
        z = length_normalize(z)
        a = self.low_actor(self.low_actor_input(obs, z))
        if temperature > 0:
            a = a + temperature * noise(a)
        return a.clamp(-1.0, 1.0), z

    def high_actor_input(self, obs: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
        """What π^h reads for state ``obs`` and goal ``goal``: [s; g] (paper Algorithm 2)."""
        return torch.cat([obs, goal], dim=-1)

    def low_actor_input(self, obs: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        """What π^ℓ reads for state ``obs`` and subgoal representation ``z``: [s; z] (paper Algorithm 2); for frames
        [Impala(s); z] (OGBench's ``GCEncoder(state_encoder=encoder_module(), ...)``)."""
        return torch.cat([features(self.low_state, obs), z], dim=-1)

    def high_actor_bc(self, batch: dict, weights: torch.Tensor | None) -> tuple[torch.Tensor, dict]:
        """-mean(w · log π^h(φ(s, s_target) | high_actor_input(s, g))); the target φ gets no gradient."""
        with torch.no_grad():
            target = self.goal_rep(batch["observations"], batch["high_targets"])
        mean = self.high_actor(self.high_actor_input(batch["observations"], batch["high_goals"]))
        return weighted_bc(mean, target, weights)

    def low_actor_bc(self, batch: dict, weights: torch.Tensor | None, rep_grad: bool,
                     z: torch.Tensor | None = None) -> tuple[torch.Tensor, dict]:
        """-mean(w · log π^ℓ(a | low_actor_input(s, φ(s, w)))); φ gets the gradient only when ``rep_grad``.

        ``z``: φ(s, w) computed already without gradient (reused when ``rep_grad`` is False).
        """
        if rep_grad or z is None:
            with torch.set_grad_enabled(rep_grad and torch.is_grad_enabled()):
                z = self.goal_rep(batch["observations"], batch["low_goals"])
        mean = self.low_actor(self.low_actor_input(batch["observations"], z))
        return weighted_bc(mean, batch["actions"], weights)
