"""--device auto|cpu|cuda (probe.core.devices) and, where CUDA is present, training on it.

The CUDA tests are skipped on a machine without CUDA (this project's CPU machines and CI);
bench/device_check.sh runs them on a GPU machine. Tolerance of CPU vs CUDA losses: the
CUDA run uses TF32 matmuls (10-bit mantissa, probe.core.devices.prepare) and other kernels,
so the losses of the first three steps agree to 5e-2 relative, not bit for bit (HIQL's AWR
weights exp(α·A) amplify a TF32 rounding of A by α ≈ 3-10).
"""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
import torch
from test_vectorize import tiny_data

from probe.config import defaults as config
from probe.core.devices import resolve_device, to_device
from probe.core.errors import ProbeError

CUDA = torch.cuda.is_available()
needs_cuda = pytest.mark.skipif(not CUDA, reason="needs a CUDA device")
CPU_VS_CUDA_RTOL = 5e-2


def test_auto_is_cuda_exactly_when_cuda_is_present():
    assert resolve_device("auto") == ("cuda" if CUDA else "cpu")
    assert resolve_device("cpu") == "cpu"


def test_unknown_device_is_refused():
    with pytest.raises(ProbeError, match="unknown device 'gpu'"):
        resolve_device("gpu")


@pytest.mark.skipif(CUDA, reason="checks the refusal on a machine without CUDA")
def test_cuda_without_cuda_is_one_line_exit_2(tmp_path):
    with pytest.raises(ProbeError, match="no CUDA device"):
        resolve_device("cuda")
    out = subprocess.run([sys.executable, "-m", "probe", "train", "--device", "cuda", "--out", str(tmp_path / "r")],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 2
    assert out.stderr.count("\n") == 1 and "no CUDA device is available" in out.stderr
    assert not (tmp_path / "r").exists() or not any((tmp_path / "r").iterdir())


def test_to_device_on_cpu_shares_the_array_values():
    a = np.arange(6, dtype=np.int64).reshape(2, 3)
    t = to_device(a, "cpu")
    assert t.device.type == "cpu" and t.tolist() == a.tolist()


def _losses(device: str, kind: str, steps: int = 5) -> list[float]:
    """Losses of ``steps`` training steps of CARL (kind 'carl') or HIQL+CARL (kind 'hiql+carl') on ``device``."""
    from support import build_agent

    from models import build_method
    from probe.core.devices import prepare
    from probe.data.goal_sampling import AgentBatcher, aux_stream
    from probe.data.segments import SegmentBatcher, SegmentIndex
    from probe.training.loop import make_optimizer

    prepare(device)
    data = tiny_data(6, 40)
    rng = np.random.default_rng(0)
    if kind == "carl":
        cfg = dict(config.config_for("pointmaze"), k=5, batch_size=32, seed=0)
        index = SegmentIndex(data, cfg["k"], cfg["stride"])
        batcher = SegmentBatcher(data, index, device)
        torch.manual_seed(0)
        model = build_method("carl", 2, 2, cfg, window_len=index.window_len).to(device)
        sample = lambda step: batcher.sample(rng, cfg["batch_size"])  # noqa: E731
        after = None
    else:
        cfg = dict(config.agent_config(kind, "pointmaze-medium-navigate-v0"), k=5, batch_size=32, seed=0)
        cfg.update(obs_dim=2, action_dim=2)
        model = build_agent(2, 2, cfg).to(device)
        batcher = AgentBatcher(data, cfg, device, with_segments=True)
        sample = lambda step: batcher.sample(rng, cfg["batch_size"], aux=True, aux_rng=aux_stream(0, step))  # noqa: E731
        after = model.update_target
    opt = make_optimizer(model.parameters(), cfg)
    losses = []
    for step in range(steps):
        loss, _ = model.loss(sample(step))
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        if after is not None:
            after()
        losses.append(loss.detach())
    return torch.stack(losses).cpu().tolist()


@needs_cuda
@pytest.mark.parametrize("kind", ["carl", "hiql+carl"])
def test_cuda_and_cpu_losses_agree_from_the_same_seed(kind):
    cpu, cuda = _losses("cpu", kind, steps=3), _losses("cuda", kind, steps=3)
    np.testing.assert_allclose(cuda, cpu, rtol=CPU_VS_CUDA_RTOL)


@needs_cuda
@pytest.mark.parametrize("kind", ["carl", "hiql+carl"])
def test_a_cuda_training_step_never_syncs_the_host(kind):
    """torch's sync debug mode raises on any synchronising call (.item(), a pageable copy, ...)."""
    _losses("cuda", kind, steps=2)  # warm-up: allocator, pinned blocks, kernels
    torch.cuda.set_sync_debug_mode("error")
    try:
        _steps_without_reading("cuda", kind)
    finally:
        torch.cuda.set_sync_debug_mode("default")


def _steps_without_reading(device: str, kind: str) -> None:
    """A few training steps whose results are never read on the host."""
    from support import build_agent

    from probe.data.goal_sampling import AgentBatcher, aux_stream
    from probe.training.loop import make_optimizer

    base = "hiql+carl" if kind != "carl" else "hgcbc+carl"
    cfg = dict(config.agent_config(base, "pointmaze-medium-navigate-v0"), k=5, batch_size=32, seed=0)
    data = tiny_data(6, 40)
    agent = build_agent(2, 2, cfg).to(device)
    batcher = AgentBatcher(data, cfg, device, with_segments=True)
    opt = make_optimizer(agent.parameters(), cfg)
    rng = np.random.default_rng(0)
    for step in range(3):
        loss, _info = agent.loss(batcher.sample(rng, 32, aux=True, aux_rng=aux_stream(0, step)))
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        agent.update_target()


@needs_cuda
def test_fit_trains_a_run_on_cuda_that_loads_on_cpu(tmp_path):
    from probe.core.runtime import Runtime
    from probe.training.loop import train
    from probe.training.runs import load_method

    data = tiny_data(6, 40)
    cfg = dict(config.config_for("pointmaze"), k=5, batch_size=32, steps=60, eval_interval=30, eval_batches=2,
               checkpoint_interval=30, dataset="tiny", dataset_sha256="0", seed=0)
    row = train([dict(cfg, method="carl")], [tmp_path / "carl" / "seed0"], data, data,
                Runtime("cuda", progress=False))[0]
    assert np.isfinite(row["val_loss"])
    model, saved = load_method(tmp_path / "carl" / "seed0")
    assert saved["step"] == 60 and next(model.parameters()).device.type == "cpu"


def test_device_check_script_is_valid_bash():
    """bench/device_check.sh parses; its --dry-run (the whole check on the CPU at tiny sizes, ~2 CPU-minutes)
    is run by hand, not here (bench/RESULTS.md)."""
    from pathlib import Path

    script = Path(__file__).resolve().parents[1] / "bench" / "device_check.sh"
    out = subprocess.run(["bash", "-n", str(script)], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert "--dry-run" in script.read_text()
