"""CARL and its ablations on image frames: OGBench's crop, φ on uint8 pairs, the one training loop with resume."""

import numpy as np
import pytest
import torch

from models import build_method
from models.encoders import ImageStateGoalEncoder
from probe.config import defaults as config
from probe.core.runtime import Runtime
from probe.data.frames.augment import maybe_augment, random_crop
from probe.data.observations import obs_tensor, observation_sizes
from probe.data.segments import SegmentBatcher, SegmentIndex
from probe.training.loop import train
from probe.training.runs import load_checkpoint, load_method

QUIET = Runtime(progress=False)


def _frames_data(n_traj=2, length=30, action_dim=5, seed=0) -> dict:
    """A compact dataset of uint8 frames [N, 64, 64, 3] (OGBench's visual layout), two trajectories."""
    rng = np.random.default_rng(seed)
    n = n_traj * length
    valids = np.ones(n, np.float32)
    valids[length - 1::length] = 0.0
    return {"observations": rng.integers(0, 256, (n, 64, 64, 3), dtype=np.uint8),
            "actions": rng.uniform(-1, 1, (n, action_dim)).astype(np.float32),
            "terminals": (1.0 - valids).astype(np.float32), "valids": valids}


def _visual_cfg(method: str, steps: int) -> dict:
    cfg = config.config_for("visual-cube")
    cfg.update(method=method, steps=steps, batch_size=8, k=4, seed=3, eval_interval=2, checkpoint_interval=2,
               phi_hidden=(16,), psi_hidden=(16,), head_hidden=(16,), rep_dim=8, eval_batches=1, encoder="impala_debug",
               dataset="tiny-visual", dataset_sha256="0" * 64)
    return cfg


def test_visual_config_cites_ogbench_settings():
    cube, maze = config.config_for("visual-cube"), config.config_for("visual-humanoidmaze")
    assert (cube["encoder"], cube["batch_size"], cube["p_aug"], cube["k"], cube["temperature"]) == \
        ("impala_small", 256, 0.5, 10, 0.05)
    assert (maze["p_aug"], maze["k"], maze["stride"], maze["temperature"]) == (0.0, 100, 4, 0.1)
    hiql = config.agent_config("hiql", "visual-humanoidmaze-medium-navigate-v0")
    assert (hiql["subgoal_steps"], hiql["discount"], hiql["low_actor_rep_grad"]) == (100, 0.995, True)
    assert config.agent_config("hiql", "visual-cube-single-play-v0")["subgoal_steps"] == 10
    assert observation_sizes((7, 64, 64, 3)) == {"obs_dim": 12288, "obs_shape": [64, 64, 3]}


def test_random_crop_is_ogbench_edge_pad_and_crop():
    rng = np.random.default_rng(0)
    frames = rng.integers(0, 256, (5, 64, 64, 3), dtype=np.uint8)
    offsets = rng.integers(0, 7, (5, 2))
    out = random_crop(torch.from_numpy(frames), offsets).numpy()
    for b in range(5):
        padded = np.pad(frames[b], ((3, 3), (3, 3), (0, 0)), mode="edge")
        dy, dx = offsets[b]
        np.testing.assert_array_equal(out[b], padded[dy:dy + 64, dx:dx + 64])
    assert out.dtype == np.uint8
    batch = {"s": torch.from_numpy(frames), "g": torch.from_numpy(frames.copy()), "a": torch.zeros(5, 2)}
    aug = maybe_augment(batch, np.random.default_rng(1), 1.0)
    assert torch.equal(aug["s"], aug["g"])  # one offset per sample, shared by its observation and goal
    assert not torch.equal(aug["s"], batch["s"])
    state = np.random.default_rng(2)
    assert maybe_augment(batch, state, 0.0) is batch and state.random() == np.random.default_rng(2).random()


def test_frames_stay_uint8_until_the_encoder():
    data = _frames_data()
    obs = obs_tensor(data["observations"])
    assert obs.dtype == torch.uint8 and obs.data_ptr() == data["observations"].__array_interface__["data"][0]
    batch = SegmentBatcher(data, SegmentIndex(data, 4)).sample(np.random.default_rng(0), 6)
    assert batch["s"].dtype == torch.uint8 and batch["s"].shape == (6, 64, 64, 3)
    phi = ImageStateGoalEncoder("impala_debug", (64, 64, 3), (16,), 8)
    assert phi(batch["s"], batch["g"]).shape == (6, 8)
    with pytest.raises(ValueError, match="uint8"):
        phi(batch["s"].float(), batch["g"].float())


def _resume_matches_uninterrupted(tmp_path, make_cfg, steps: int, data: dict, val: dict):
    """Train ``steps`` at once and in two sessions (stopped halfway); the uninterrupted run's directory, after
    checking the two checkpoints are equal tensor for tensor."""
    full, parts = tmp_path / "full", tmp_path / "parts"
    train([make_cfg(steps)], [full], data, val, QUIET)
    train([make_cfg(steps // 2)], [parts], data, val, QUIET)
    train([make_cfg(steps)], [parts], data, val, QUIET)
    a, b = load_checkpoint(full / "checkpoint.pt"), load_checkpoint(parts / "checkpoint.pt")
    assert a["step"] == b["step"] == steps
    assert all(torch.equal(a["model"][k], b["model"][k]) for k in a["model"])
    return full


@pytest.mark.parametrize("method", ["carl", "single-action-idm"])
def test_visual_method_trains_resumes_and_reloads(tmp_path, method):
    data, val = _frames_data(), _frames_data(seed=1)
    full = _resume_matches_uninterrupted(tmp_path, lambda n: _visual_cfg(method, n), 6, data, val)
    model, cfg = load_method(full)
    assert list(cfg["obs_shape"]) == [64, 64, 3] and cfg["encoder"] == "impala_debug" and cfg["obs_dim"] == 12288
    s = torch.from_numpy(data["observations"][:3])
    assert model.embed(s, s).shape == (3, 8)


def test_visual_cube_batches_are_cropped_with_p_aug():
    cfg = dict(_visual_cfg("carl", 1), obs_dim=12288, obs_shape=[64, 64, 3], action_dim=5)
    model = build_method("carl", 12288, 5, cfg, window_len=4)
    from probe.training.samplers import method_samplers

    data = _frames_data()
    sample, _ = method_samplers(data, None, [cfg], [model])
    plain, _ = method_samplers(data, None, [dict(cfg, p_aug=0.0)], [model])
    cropped = [not torch.equal(sample(0, np.random.default_rng(s))["s"], plain(0, np.random.default_rng(s))["s"])
               for s in range(20)]
    assert 3 <= sum(cropped) <= 17  # about half the batches (p_aug 0.5)


def test_visual_seeds_vectorise_and_bf16_trains(tmp_path):
    data, val = _frames_data(), _frames_data(seed=1)
    c0, c1 = _visual_cfg("carl", 4), dict(_visual_cfg("carl", 4), seed=4)
    train([c0, c1], [tmp_path / "v0", tmp_path / "v1"], data, val, QUIET)
    for cfg, vec in ((c0, "v0"), (c1, "v1")):
        train([cfg], [tmp_path / f"alone-{vec}"], data, val, QUIET)
        a, b = (load_checkpoint(tmp_path / d / "checkpoint.pt")["model"] for d in (f"alone-{vec}", vec))
        for key in a:
            torch.testing.assert_close(b[key], a[key], rtol=1e-3, atol=1e-4)
    train([dict(c0, precision="bf16")], [tmp_path / "bf16"], data, val, QUIET)
    rows = (tmp_path / "bf16" / "metrics.jsonl").read_text().splitlines()
    assert len(rows) >= 2 and all("nan" not in r.lower() for r in rows)


def test_every_segment_of_frames_embeds_like_one_pair_at_a_time(tmp_path):
    from probe.analysis.embed import embed_pairs, embed_segments, random_embeddings, segment_goals

    data = _frames_data()
    train([_visual_cfg("carl", 2)], [tmp_path / "run"], data, None, QUIET)
    model, cfg = load_method(tmp_path / "run")
    index = SegmentIndex(data, cfg["k"], cfg["stride"])
    emb = embed_segments(model, data, index, batch_size=7, progress=False)
    goals = segment_goals(index)
    one = embed_pairs(model, data["observations"][index.starts[:5]], data["observations"][goals[:5]])
    np.testing.assert_allclose(emb[:5], one, rtol=1e-5, atol=1e-6)
    rand, info, _ = random_embeddings(tmp_path / "random", dict(config.config_for("visual-cube"), **{
        k: cfg[k] for k in ("phi_hidden", "rep_dim", "encoder")}), data, 4, "0" * 64, progress=False)
    assert rand.shape == (len(index), 8) and info["method"] == "random"


def _visual_agent_cfg(agent: str, steps: int) -> dict:
    cfg = config.agent_config(agent, "visual-cube-single-play-v0")
    cfg.update(steps=steps, batch_size=8, k=4, subgoal_steps=4, seed=2, eval_interval=2, checkpoint_interval=2,
               eval_batches=1, actor_hidden=(16,), value_hidden=(16,), psi_hidden=(16,), head_hidden=(16,),
               encoder="impala_debug", dataset="tiny-visual", dataset_sha256="0" * 64)
    return cfg


@pytest.mark.parametrize("agent", ["hiql", "hiql+carl"])
def test_visual_hiql_has_ogbenchs_five_trunks_trains_resumes_and_acts(tmp_path, agent):
    from models.impala import ImpalaEncoder
    from probe.training.runs import load_agent

    data, val = _frames_data(), _frames_data(seed=1)
    full = _resume_matches_uninterrupted(tmp_path, lambda n: _visual_agent_cfg(agent, n), 4, data, val)
    model, cfg = load_agent(full)
    trunks = {name for name, m in model.named_modules() if isinstance(m, ImpalaEncoder)}
    # φ's, the value's and its target's state encoders, the low actor's and the high actor's (OGBench hiql.py)
    assert trunks >= {"goal_rep.trunk", "value.state_encoder", "target_value.state_encoder", "low_state",
                      "high_actor.encoder"}
    s = torch.from_numpy(data["observations"][:3])
    actions, z = model.act(s, s)
    assert actions.shape == (3, 5) and z.shape == (3, cfg["rep_dim"])
    assert model.encoder.embed(s, s).shape == (3, cfg["rep_dim"])
