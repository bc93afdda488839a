"""The HIQL variant whose actors see the state only through φ (the rooms experiment's ``--actor-inputs phi``).

Paper-faithful HIQL(+CARL) (Algorithm 2) feeds the actors raw state: π^h(z | s, g) and
π^ℓ(a | s, z). With global (x, y) in s, zero-shot transfer to another room would need the
actors to extrapolate. The paper's text also says "the policy should transfer through the
shared representation", and its Algorithm 1 writes the learner as π(· | φ(s, g)). This
variant reads it that way: π^h(z | φ(s, g)) and π^ℓ(a | z), everything else (value, φ, the
auxiliary objective, AWR weights, sampling) as HIQL. The high actor's input φ(s, g) carries
no gradient into φ (HIQL's high actor does not train φ either).
"""

from __future__ import annotations

import torch

from models.agents.common import GaussianActor
from models.agents.hiql import HIQL


class LocalInputsHIQL(HIQL):
    """HIQL whose actors take φ only: π^h(z | φ(s, g)), π^ℓ(a | z)."""

    def __init__(self, obs_dim: int, action_dim: int, cfg: dict, window_len: int | None = None):
        super().__init__(obs_dim, action_dim, cfg, window_len)
        rep = int(cfg["rep_dim"])
        self.high_actor = GaussianActor(rep, tuple(cfg["actor_hidden"]), rep)
        self.low_actor = GaussianActor(rep, tuple(cfg["actor_hidden"]), action_dim)

    def high_actor_input(self, obs: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
        """φ(s, g), without gradient into φ."""
        with torch.no_grad():
            return self.goal_rep(obs, goal)

    def low_actor_input(self, obs: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        """The subgoal representation ``z`` alone (``obs`` unused)."""
        return z
