"""The rooms variant in which both actors see the state only through φ (issue 14, ``--actor-inputs phi``).

Paper-faithful HIQL(+CARL) (Algorithm 2) feeds the actors raw state: π^h(z | s, g) and
π^ℓ(a | s, z). With global (x, y) in s, zero-shot transfer to another room would need the
actors to extrapolate. The paper's text also says "the policy should transfer through the
shared representation", and its Algorithm 1 writes the learner as π(· | φ(s, g)). This
variant reads it that way: π^h(z | φ(s, g)) and π^ℓ(a | z), everything else (value, φ, the
auxiliary objective, AWR weights, sampling) as HIQL. The high actor's input φ(s, g) carries
no gradient into φ (HIQL's high actor does not train φ either).

Runs live in ``<out>/rooms<N>/<agent>-phi/seed<S>`` with ``actor_inputs = "phi"`` in their config.
"""

from __future__ import annotations

from pathlib import Path

import torch

from models.agents.base import weighted_bc
from models.agents.common import GaussianActor, length_normalize
from models.agents.hiql import HIQL
from probe.core.errors import ProbeError

SUFFIX = "-phi"  # run directory name of a variant arm: <agent>-phi
IDENTITY_KEYS_EXTRA = ("actor_inputs",)


class LocalInputsHIQL(HIQL):
    """HIQL whose actors take φ only: π^h(z | φ(s, g)), π^ℓ(a | z)."""

    def __init__(self, obs_dim: int, action_dim: int, cfg: dict, window_len: int | None = None):
        super().__init__(obs_dim, action_dim, cfg, window_len)
        rep = int(cfg["rep_dim"])
        self.high_actor = GaussianActor(rep, tuple(cfg["actor_hidden"]), rep)
        self.low_actor = GaussianActor(rep, tuple(cfg["actor_hidden"]), action_dim)

    @torch.no_grad()
    def act(self, obs: torch.Tensor, goal: torch.Tensor, temperature: float = 0.0,
            generator: torch.Generator | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """As :meth:`HierarchicalAgent.act` (temperature 0: the means) with φ-only actor inputs."""
        def noise(x):
            return torch.randn(x.shape, generator=generator, dtype=x.dtype).to(x.device)

        z = self.high_actor(self.goal_rep(obs, goal))
        if temperature > 0:
            z = z + temperature * noise(z)
        z = length_normalize(z)
        a = self.low_actor(z)
        if temperature > 0:
            a = a + temperature * noise(a)
        return a.clamp(-1.0, 1.0), z

    def low_action(self, obs: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        """The low-level actor's mean action for subgoal representation ``z`` (``obs`` unused)."""
        return self.low_actor(z)

    def high_actor_bc(self, batch: dict, weights: torch.Tensor | None) -> tuple[torch.Tensor, dict]:
        """-mean(w · log π^h(φ(s, s_target) | φ(s, g))); neither φ gets a gradient."""
        with torch.no_grad():
            target = self.goal_rep(batch["observations"], batch["high_targets"])
            inputs = self.goal_rep(batch["observations"], batch["high_goals"])
        mean = self.high_actor(inputs)
        return weighted_bc(mean, target, weights)

    def low_actor_bc(self, batch: dict, weights: torch.Tensor | None, rep_grad: bool,
                     z: torch.Tensor | None = None) -> tuple[torch.Tensor, dict]:
        """-mean(w · log π^ℓ(a | φ(s, w))); φ gets the gradient only when ``rep_grad``."""
        if rep_grad or z is None:
            with torch.set_grad_enabled(rep_grad and torch.is_grad_enabled()):
                z = self.goal_rep(batch["observations"], batch["low_goals"])
        mean = self.low_actor(z)
        log_prob = GaussianActor.log_prob(mean, batch["actions"])
        w = torch.ones_like(log_prob) if weights is None else weights
        loss = -(w * log_prob).mean()
        return loss, {"actor_loss": loss.detach(), "bc_log_prob": log_prob.detach().mean(),
                      "mse": ((mean - batch["actions"]) ** 2).detach().mean()}


def build_local_agent(obs_dim: int, action_dim: int, cfg: dict) -> LocalInputsHIQL:
    """The variant of a HIQL agent (``cfg['base']`` must be hiql), initialised per component from ``cfg['seed']``."""
    if cfg.get("base") != "hiql":
        raise ProbeError(f"--actor-inputs phi needs a HIQL agent, got {cfg.get('agent')!r}")
    from probe.data.segments import window_len

    agent = LocalInputsHIQL(obs_dim, action_dim, cfg, window_len(cfg["k"], cfg["stride"]) if cfg.get("aux") else None)
    if cfg.get("seed") is not None:
        agent.initialise(int(cfg["seed"]))
    return agent


def train_local_agent(agent_name: str, train_data: dict, cfg: dict, directory: Path, progress: bool = True,
                      device: str = "cpu", aux_data: dict | None = None) -> dict:
    """Train (or resume) the variant of ``agent_name`` to ``cfg['steps']`` as :func:`probe.training.loop.train_agent`
    does (same sampler streams, no validation data); returns the final metrics row."""
    from probe.data.goal_sampling import AgentBatcher, aux_stream
    from probe.training.runs import AGENT_IDENTITY_KEYS
    from probe.training.loop import fit

    cfg = dict(cfg, agent=agent_name, method=agent_name, actor_inputs="phi",
               obs_dim=int(train_data["observations"].shape[1]), action_dim=int(train_data["actions"].shape[1]))
    torch.manual_seed(cfg["seed"])
    agent = build_local_agent(cfg["obs_dim"], cfg["action_dim"], cfg).to(device)
    aux = agent.aux is not None
    batcher = AgentBatcher(train_data, cfg, device, with_segments=aux, aux_data=aux_data)

    def sample_batch(rng, step):
        return batcher.sample(rng, cfg["batch_size"], aux=aux, single=agent.single,
                              aux_rng=aux_stream(cfg["seed"], step) if aux else None)

    return fit(agent, sample_batch, None, cfg, directory, AGENT_IDENTITY_KEYS + IDENTITY_KEYS_EXTRA,
               after_step=agent.update_target, progress=progress, desc=agent_name + SUFFIX, device=device)


def load_local_agent(directory: Path, device: str = "cpu") -> tuple[LocalInputsHIQL, dict]:
    """A trained variant agent and its config (with ``step``) from its run directory."""
    from probe.training.runs import read_run, restored

    ckpt_path, ckpt = read_run(directory)
    cfg = ckpt["config"]
    if cfg.get("actor_inputs") != "phi":
        raise ProbeError(f"{directory} is not an --actor-inputs phi run")
    agent, cfg = restored(build_local_agent(cfg["obs_dim"], cfg["action_dim"], cfg), ckpt, ckpt_path)
    return agent.to(device), cfg
