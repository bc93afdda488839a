"""``probe data generate visual-humanoidmaze-medium-navigate-v0``: real MuJoCo renders (MUJOCO_GL=egl) of a small
source cut from the shipped sample (100 frames), the bytes over --workers and a resumed run, the source's rows kept
byte for byte, and the one-line refusals (no GL backend, options that do not apply)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from test_bad_inputs import refused

from probe.cli.main import main
from probe.core import io as pio
from probe.data import datasets

ROOT = Path(__file__).resolve().parent.parent
NAME = "visual-humanoidmaze-medium-navigate-v0"
SAMPLE = datasets.SAMPLES_DIR / "humanoidmaze-medium-navigate-v0.npz"
KEPT = ("actions", "terminals", "qpos", "qvel")


def small_source(d: Path) -> Path:
    """Two train trajectories (40 and 30 steps) and one val (30 steps), cut from the shipped sample's episodes."""
    d.mkdir(parents=True, exist_ok=True)
    with np.load(SAMPLE) as z:
        sample = {k: z[k] for k in ("observations", *KEPT)}
    for suffix, spans in (("", [(0, 40), (1001, 1031)]), ("-val", [(2002, 2032)])):
        arrays = {k: np.concatenate([sample[k][a:b] for a, b in spans]) for k in sample}
        arrays["terminals"] = np.zeros(len(arrays["terminals"]), bool)
        arrays["terminals"][np.cumsum([b - a for a, b in spans]) - 1] = True
        np.savez(d / f"small{suffix}.npz", **arrays)
    return d / "small.npz"


def generate(source: Path, out: Path, *extra: str) -> list[Path]:
    assert main(["data", "generate", NAME, "--source", str(source), "--out", str(out), "--no-progress", *extra]) == 0
    return [out / f"{NAME}.npz", out / f"{NAME}-val.npz"]


@pytest.mark.slow
def test_rendering_is_the_same_bytes_over_workers_and_resumes(tmp_path, capsys, monkeypatch):
    source = small_source(tmp_path / "src")
    one = generate(source, tmp_path / "one", "--workers", "1")
    two = generate(source, tmp_path / "two", "--workers", "2")
    shas = [pio.sha256_file(p) for p in one]
    assert shas == [pio.sha256_file(p) for p in two]
    meta = pio.read_json_bounded(tmp_path / "one" / f"{NAME}.meta.json")
    if meta["gl_renderer"].startswith("llvmpipe"):  # an SSE-width llvmpipe (a CPU without AVX) renders the same
        monkeypatch.setenv("LP_NATIVE_VECTOR_WIDTH", "128")
        three = generate(source, tmp_path / "three")
        assert [pio.sha256_file(p) for p in three] == shas
        assert "128 bits" in pio.read_json_bounded(tmp_path / "three" / f"{NAME}.meta.json")["gl_renderer"]
        monkeypatch.delenv("LP_NATIVE_VECTOR_WIDTH")
    for path, src in zip(one, (source, datasets.val_path_for(source))):
        with np.load(path) as ours, np.load(src) as theirs:
            for key in KEPT:  # the source's bytes: behaviour labels, replays and segment indices align
                assert ours[key].dtype == theirs[key].dtype and ours[key].tobytes() == theirs[key].tobytes(), key
            frames = ours["observations"]
            assert frames.shape == (len(theirs["terminals"]), 64, 64, 3) and frames.dtype == np.uint8
            assert len({f.tobytes() for f in frames}) == len(frames)  # every state its own frame
    assert meta["sha256"] == {one[0].name: shas[0], one[1].name: shas[1]}
    assert meta["gl_backend"] == os.environ.get("MUJOCO_GL", "glfw") and meta["gl_renderer"] != "unknown"
    assert meta["rendered_from"]["train"]["sha256"] == pio.sha256_file(source)
    # resumed: the finished episodes are kept (not rendered again), a missing one is rendered, the same bytes
    work = tmp_path / "one" / f"{NAME}.work"
    kept = {p.name: p.stat().st_mtime_ns for p in work.glob("train_*.npz")}
    (work / "val_00000.npz").unlink()
    for path in one:
        path.unlink()
    generate(source, tmp_path / "one")
    assert [pio.sha256_file(p) for p in one] == shas
    assert {p.name: p.stat().st_mtime_ns for p in work.glob("train_*.npz")} == kept
    # episodes of two renderers (a run resumed on another machine) are refused, not mixed
    episode = dict(np.load(work / "val_00000.npz"))
    np.savez_compressed(work / "val_00000.npz", **dict(episode, gl_renderer=np.array("softpipe")))
    refused(capsys, ["data", "generate", NAME, "--source", str(source), "--out", str(tmp_path / "one")],
            "rendered by 2 renderers", tmp_path / "one" / one[0].name)
    # the file is a visual dataset: its frames memory-mapped, data info names them
    data = datasets.load_dataset(one[0], "visual-humanoidmaze")
    assert isinstance(data["observations"], np.memmap)
    capsys.readouterr()
    assert main(["data", "info", str(one[0])]) == 0
    assert "frames (64, 64, 3) uint8" in capsys.readouterr().out


@pytest.mark.slow
def test_a_replayed_state_renders_what_ogbenchs_env_observed():
    from probe.envs.rendering import make_visual_env

    env = make_visual_env("visual-humanoidmaze-medium-v0")
    env.reset(seed=0)
    u = env.unwrapped
    rng = np.random.default_rng(0)
    for _ in range(5):
        observed, *_ = env.step(rng.uniform(-1, 1, env.action_space.shape))
    qpos, qvel = u.data.qpos.copy(), u.data.qvel.copy()
    env.reset(seed=1)
    u.set_state(qpos, qvel)
    assert np.array_equal(u.render(), observed)
    env.close()


@pytest.mark.parametrize("gl", ["bogus", "osmesa"])
def test_no_gl_backend_is_one_line_naming_mujoco_gl_and_the_package(tmp_path, gl):
    if gl == "osmesa" and any(Path(d, "libOSMesa.so.8").exists() for d in ("/usr/lib/x86_64-linux-gnu", "/usr/lib")):
        pytest.skip("libosmesa6 is installed: osmesa renders")
    source = small_source(tmp_path / "src")
    out = tmp_path / "out"
    code = "import sys; from probe.cli.main import main; sys.exit(main(sys.argv[1:]))"
    proc = subprocess.run([sys.executable, "-W", "ignore", "-c", code, "data", "generate", NAME, "--source",
                           str(source), "--out", str(out)], capture_output=True, text=True, cwd=ROOT, timeout=120,
                          env=dict(os.environ, MUJOCO_GL=gl, PYTHONPATH=str(ROOT)))
    err = [line for line in proc.stderr.splitlines() if line.strip()]
    assert proc.returncode == 2 and len(err) == 1, proc.stderr
    assert f"MUJOCO_GL={gl}" in err[0] and ("libosmesa6" in err[0] if gl == "osmesa" else "libegl1" in err[0])
    assert not out.exists()


@pytest.mark.parametrize("argv, expect", [
    (["--seed", "3"], "--seed does not apply to a rendered dataset"),
    (["--episode-steps", "10"], "--episode-steps does not apply"),
    (["--source", "/nonexistent/x.npz"], "source dataset /nonexistent/x.npz not found"),
    (["--episodes", "31", "--force"], "--episodes 31: the source has 30 train trajectories"),
], ids=["seed", "episode_steps", "missing_source", "too_many_episodes"])
def test_options_that_do_not_apply_are_refused(capsys, tmp_path, argv, expect):
    refused(capsys, ["data", "generate", NAME, "--out", str(tmp_path / "out"), *argv], expect, tmp_path)
    assert not (tmp_path / "out").exists()


def test_source_is_for_rendered_datasets_only(capsys, tmp_path):
    refused(capsys, ["data", "generate", "pointmaze", "--source", str(SAMPLE), "--out", str(tmp_path / "o")],
            "--source applies to a rendered (visual) dataset", tmp_path)
