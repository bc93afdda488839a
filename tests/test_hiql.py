"""HIQL / HGCBC losses against hand computations on tiny batches; gradient flow; training and loading."""

import json
import math

import pytest
import torch
from support import build_agent

from models.agents.common import GaussianActor, awr_weights, expectile_loss, length_normalize
from models.objectives import info_nce
from probe.config import defaults as config
from probe.core import io as pio
from probe.core.runtime import Runtime
from probe.data import datasets
from probe.training.loop import train
from probe.training.runs import load_agent, load_checkpoint, load_encoder, load_method

QUIET = Runtime(progress=False)  # the runs of these tests draw no progress bars

OBS, ACT, B = 2, 2, 5


def _cfg(agent="hiql", **kw):
    cfg = config.agent_config(agent, "pointmaze-medium-navigate-v0")
    cfg.update(actor_hidden=(8, 8), value_hidden=(8, 8), psi_hidden=(8,), head_hidden=(8,), k=3, subgoal_steps=3,
               rep_dim=4, **kw)
    return cfg


def _batch(seed=0, aux_window=3):
    g = torch.Generator().manual_seed(seed)
    r = lambda *s: torch.randn(*s, generator=g)  # noqa: E731
    masks = torch.tensor([1.0, 0.0, 1.0, 1.0, 0.0])
    return {"observations": r(B, OBS), "next_observations": r(B, OBS), "actions": r(B, ACT).clamp(-1, 1),
            "value_goals": r(B, OBS), "low_goals": r(B, OBS), "high_goals": r(B, OBS), "high_targets": r(B, OBS),
            "rewards": masks - 1.0, "masks": masks, "aux_goals": r(B, OBS), "aux_actions": r(B, aux_window * ACT)}


def _agent(agent="hiql", seed=0, **kw):
    torch.manual_seed(seed)
    a = build_agent(OBS, ACT, _cfg(agent, **kw))
    with torch.no_grad():  # make the target heads differ from the online ones
        for p in (a.target_value.parameters() if hasattr(a, "target_value") else []):
            p.add_(0.1 * torch.randn_like(p))
    return a


def test_expectile_and_awr_by_hand():
    adv = torch.tensor([1.0, -2.0, 0.0])
    diff = torch.tensor([2.0, 3.0, -1.0])
    torch.testing.assert_close(expectile_loss(adv, diff, 0.7), torch.tensor([0.7 * 4, 0.3 * 9, 0.7 * 1]))
    torch.testing.assert_close(awr_weights(torch.tensor([0.0, 0.5, 2.0]), 3.0),
                               torch.tensor([1.0, math.exp(1.5), 100.0]))


def test_gaussian_log_prob_and_length_normalize():
    mean, x = torch.randn(4, 3), torch.randn(4, 3)
    ref = torch.distributions.Normal(mean, 1.0).log_prob(x).sum(-1)
    torch.testing.assert_close(GaussianActor.log_prob(mean, x), ref)
    z = length_normalize(torch.randn(6, 10))
    torch.testing.assert_close(z.norm(dim=-1), torch.full((6,), math.sqrt(10)))


def test_value_loss_by_hand():
    agent, b = _agent(), _batch()
    gamma, kappa = agent.cfg["discount"], agent.cfg["expectile"]
    s, s2, g = b["observations"], b["next_observations"], b["value_goals"]
    with torch.no_grad():
        z, z2 = agent.goal_rep(s, g), agent.goal_rep(s2, g)
        heads = lambda m, x, zz: [m.heads[i](torch.cat([x, zz], -1)).squeeze(-1) for i in (0, 1)]  # noqa: E731
        nt1, nt2 = heads(agent.target_value, s2, z2)
        t1, t2 = heads(agent.target_value, s, z)
        v1, v2 = heads(agent.value, s, z)
        adv = b["rewards"] + gamma * b["masks"] * torch.minimum(nt1, nt2) - (t1 + t2) / 2
        expected = 0.0
        for nt, v in ((nt1, v1), (nt2, v2)):
            diff = b["rewards"] + gamma * b["masks"] * nt - v
            w = torch.where(adv >= 0, kappa, 1 - kappa)
            expected += (w * diff**2).mean()
    loss, info = agent.value_loss(b)
    torch.testing.assert_close(loss, expected)
    assert info["value_loss"].item() == pytest.approx(expected.item())


def test_actor_losses_by_hand():
    agent, b = _agent(), _batch(1)
    s = b["observations"]
    with torch.no_grad():
        def V(x, g):
            v1, v2 = agent.value(x, agent.goal_rep(x, g))
            return (v1 + v2) / 2

        adv_low = V(b["next_observations"], b["low_goals"]) - V(s, b["low_goals"])
        w = torch.clamp(torch.exp(3.0 * adv_low), max=100.0)
        mu = agent.low_actor(torch.cat([s, agent.goal_rep(s, b["low_goals"])], -1))
        logp = -0.5 * ((b["actions"] - mu) ** 2).sum(-1) - math.log(2 * math.pi)
        low_expected = -(w * logp).mean()
        adv_high = V(b["high_targets"], b["high_goals"]) - V(s, b["high_goals"])
        w = torch.clamp(torch.exp(3.0 * adv_high), max=100.0)
        target = agent.goal_rep(s, b["high_targets"])
        mu = agent.high_actor(torch.cat([s, b["high_goals"]], -1))
        logp = -0.5 * ((target - mu) ** 2).sum(-1) - 0.5 * 4 * math.log(2 * math.pi)
        high_expected = -(w * logp).mean()
    torch.testing.assert_close(agent.low_actor_loss(b)[0], low_expected)
    torch.testing.assert_close(agent.high_actor_loss(b)[0], high_expected)


def _grads(agent, loss):
    agent.zero_grad(set_to_none=True)
    loss.backward()
    return {name: any(p.grad is not None and p.grad.abs().sum() > 0 for p in mod.parameters())
            for name, mod in agent.named_children()}


def test_gradient_flow_matches_ogbench():
    agent, b = _agent(), _batch(2)
    assert _grads(agent, agent.value_loss(b)[0]) == {"goal_rep": True, "high_actor": False, "low_actor": False,
                                                     "value": True, "target_value": False}
    assert _grads(agent, agent.low_actor_loss(b)[0])["goal_rep"] is False  # low_actor_rep_grad=False for states
    assert _grads(agent, agent.high_actor_loss(b)[0]) == {"goal_rep": False, "high_actor": True, "low_actor": False,
                                                          "value": False, "target_value": False}
    hgcbc = _agent("hgcbc")
    assert _grads(hgcbc, hgcbc.low_actor_bc(b, None, True)[0])["goal_rep"] is True
    carl = _agent("hiql+carl")
    flows = _grads(carl, carl.aux_loss(b)[0])
    assert flows["goal_rep"] and flows["aux"] and not flows["value"]


def test_total_loss_weighting_and_shared_phi():
    agent, b = _agent("hiql+carl"), _batch(3)
    lam = agent.lambda_aux
    assert lam == 0.3 and agent.cfg["rep_dim"] == 4 and agent.aux.phi is agent.goal_rep
    with torch.no_grad():
        parts = sum(fn(b)[0] for fn in (agent.value_loss, agent.low_actor_loss, agent.high_actor_loss))
        nce, _ = info_nce(agent.goal_rep(b["observations"], b["aux_goals"]), agent.aux.psi(b["aux_actions"]),
                          agent.aux.temperature)
        loss, info = agent.loss(b)
    torch.testing.assert_close(loss, (1 - lam) * parts + lam * nce)
    assert info["loss"].item() == pytest.approx(loss.item()) and "aux_accuracy" in info
    assert len(list(agent.parameters())) == len({id(p) for p in agent.parameters()})


@pytest.mark.parametrize("agent_name,lam", [("hiql+single-action-carl", 0.5), ("hiql+multi-action-idm", 0.7),
                                            ("hiql+single-action-idm", 0.7), ("hgcbc+carl", 0.3)])
def test_ablations_plug_into_the_shared_phi(agent_name, lam):
    agent = _agent(agent_name)
    b = _batch(4, aux_window=1 if agent.single else 3)
    assert agent.lambda_aux == lam
    loss, info = agent.loss(b)
    assert torch.isfinite(loss) and "aux_loss" in info
    assert _grads(agent, agent.aux_loss(b)[0])["goal_rep"]


def test_target_update_is_polyak():
    agent = _agent()
    online = [p.clone() for p in agent.value.parameters()]
    before = [p.clone() for p in agent.target_value.parameters()]
    agent.update_target()
    for p, t0, t1 in zip(online, before, agent.target_value.parameters()):
        torch.testing.assert_close(t1, 0.005 * p + 0.995 * t0)


def _act_by_hand(agent, s, g, noise_z=0.0, noise_a=0.0):
    """OGBench's sample_actions written out: z ~ π^h(s, g), length-normalised, then a ~ π^ℓ(s, z), clipped."""
    with torch.no_grad():
        z = agent.high_actor(torch.cat([s, g], -1)) + noise_z
        z = z / z.norm(dim=-1, keepdim=True) * math.sqrt(z.shape[-1])
        return (agent.low_actor(torch.cat([s, z], -1)) + noise_a).clamp(-1, 1), z


def test_act_takes_both_means_at_temperature_zero_and_samples_with_the_generator():
    agent = _agent()
    agent.low_actor.mean.weight.data.mul_(300.0)  # large actions, so that clipping is exercised
    s, g = torch.randn(6, OBS), torch.randn(6, OBS)
    a, z = agent.act(s, g)
    a_ref, z_ref = _act_by_hand(agent, s, g)
    torch.testing.assert_close(a, a_ref)
    torch.testing.assert_close(z, z_ref)
    assert a.abs().max() == 1 and not torch.equal(a, agent.low_actor(torch.cat([s, z], -1)))  # clipped
    torch.testing.assert_close(z.norm(dim=-1), torch.full((6,), 2.0))
    temp, gen = 0.5, torch.Generator().manual_seed(7)
    a_t, z_t = agent.act(s, g, temperature=temp, generator=gen)
    ref = torch.Generator().manual_seed(7)
    noise_z = temp * torch.randn(z.shape, generator=ref)
    noise_a = temp * torch.randn(a.shape, generator=ref)
    a_ref, z_ref = _act_by_hand(agent, s, g, noise_z, noise_a)
    torch.testing.assert_close(z_t, z_ref)
    torch.testing.assert_close(a_t, a_ref)
    assert not torch.allclose(z_t, z)


def test_act_samples_on_the_models_device():
    """Noise is drawn on the model's device (the meta device stands in for CUDA: a CPU tensor fails there)."""
    agent = _agent().to("meta")
    s = torch.empty(3, OBS, device="meta")
    a, z = agent.act(s, s, temperature=1.0)
    assert a.device.type == z.device.type == "meta" and a.shape == (3, ACT)


def test_losses_return_detached_tensors():
    """No .item() inside a step: every info value is a 0-d tensor without a graph (probe.training.loop
    converts them)."""
    for name in ("hiql+carl", "hiql+multi-action-idm", "hgcbc+carl"):
        agent = _agent(name)
        b = _batch(5, aux_window=1 if agent.single else 3)
        loss, info = agent.loss(b)
        assert loss.requires_grad and {"loss", "agent_loss", "aux_loss"} <= set(info)
        for key, value in info.items():
            assert isinstance(value, torch.Tensor) and value.dim() == 0 and not value.requires_grad, key
        assert info["loss"].item() == loss.item()


def _train_cfg(tiny_pointmaze, agent, steps):
    cfg = _cfg(agent)
    cfg.update(steps=steps, batch_size=16, seed=1, eval_interval=5, checkpoint_interval=5, eval_batches=1,
               dataset="tiny", dataset_sha256=pio.sha256_file(tiny_pointmaze), env_name="pointmaze-medium-v0")
    return cfg


def test_resume_matches_uninterrupted(tmp_path, tiny_pointmaze):
    data = datasets.load_dataset(tiny_pointmaze)
    val = datasets.load_dataset(datasets.val_path_for(tiny_pointmaze))
    full, parts = tmp_path / "full", tmp_path / "parts"
    train([_train_cfg(tiny_pointmaze, "hiql+carl", 12)], [full], data, val, QUIET)
    train([_train_cfg(tiny_pointmaze, "hiql+carl", 5)], [parts], data, val, QUIET)
    train([_train_cfg(tiny_pointmaze, "hiql+carl", 12)], [parts], data, val, QUIET)
    a = load_checkpoint(full / "checkpoint.pt")
    b = load_checkpoint(parts / "checkpoint.pt")
    assert a["step"] == b["step"] == 12 and a["rng"] == b["rng"]
    for key in a["model"]:
        assert torch.equal(a["model"][key], b["model"][key]), key
    rows = [json.loads(line) for line in (parts / "metrics.jsonl").read_text().splitlines()]
    assert [r["step"] for r in rows] == sorted({r["step"] for r in rows}) and rows[-1]["step"] == 12
    assert any("train_value_value_loss" in r for r in rows) and rows[-1]["val_loss"] is not None


def test_load_encoder_and_load_method(tmp_path, tiny_pointmaze):
    data = datasets.load_dataset(tiny_pointmaze)
    train([_train_cfg(tiny_pointmaze, "hiql", 3)], [tmp_path / "run"], data, None, QUIET)
    agent, cfg = load_agent(tmp_path / "run")
    assert cfg["agent"] == cfg["method"] == "hiql" and cfg["step"] == 3
    phi, cfg2 = load_encoder(tmp_path / "run")
    s = torch.as_tensor(data["observations"][:7])
    emb = phi.embed(s, s.flip(0))
    assert emb.shape == (7, 4) and torch.allclose(emb.norm(dim=-1), torch.full((7,), 2.0))
    model, cfg3 = load_method(tmp_path / "run")  # probe umap/neighbours go through load_method
    assert torch.equal(model.embed(s, s.flip(0)), emb) and cfg3["k"] == 3 and cfg3["stride"] == 1
    torch.manual_seed(1)  # the run's seed: the agent as initialised, before its 3 steps
    fresh = build_agent(cfg["obs_dim"], cfg["action_dim"], cfg)
    g = s.flip(0)
    assert not agent.training and not torch.equal(agent.act(s, g)[1], fresh.act(s, g)[1])  # trained weights
    for net in ("high_actor", "low_actor", "goal_rep"):  # restored exactly from the checkpoint
        saved = {k.split(".", 1)[1]: v for k, v in load_checkpoint(tmp_path / "run" / "checkpoint.pt")["model"].items()
                 if k.startswith(net + ".")}
        assert all(torch.equal(v, saved[k]) for k, v in getattr(agent, net).state_dict().items())
    torch.testing.assert_close(agent.act(s, g)[0], _act_by_hand(agent, s, g)[0])
