"""Humanoid MPC generator: format, dynamics consistency, resume. Real env, real MuJoCo, tiny planner."""

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import ogbench
import pytest

from probe.core import io as pio
from probe.core.errors import ProbeError
from probe.data import datasets
from probe.data.generate import humanoid as H

NAME = "humanoidmaze-medium-navigate-v0"
TINY = dict(samples=6, iterations=1, horizon=8)
STEPS = 24


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """One short training episode (plus its validation episode) with a tiny planner."""
    out = tmp_path_factory.mktemp("humanoid")
    paths = H.generate(NAME, out, seed=3, episodes=1, transitions=None, episode_steps=STEPS, workers=1,
                       progress=False, planner=TINY)
    return out, paths


def test_tiny_generation_is_ogbench_format(tiny):
    out, paths = tiny
    train, val, meta = paths
    assert train == out / f"{NAME}.npz" and val == out / f"{NAME}-val.npz" and meta == out / f"{NAME}.meta.json"
    raw = np.load(train)
    assert sorted(raw.files) == sorted(H.OGBENCH_KEYS)
    assert raw["observations"].dtype == np.float32 and raw["observations"].shape == (STEPS, 69)
    assert raw["actions"].dtype == np.float32 and raw["actions"].shape == (STEPS, 21)
    assert raw["qpos"].shape == (STEPS, 28) and raw["qvel"].shape == (STEPS, 27)
    assert raw["terminals"].dtype == bool and raw["terminals"].sum() == 1 and raw["terminals"][-1]
    assert np.all(np.abs(raw["actions"]) <= 1.0)
    ds = ogbench.load_dataset(str(train), compact_dataset=True, add_info=True)
    assert ds["observations"].shape == (STEPS, 69)
    datasets.load_dataset(train)  # the project's validation
    datasets.load_dataset(val)
    m = json.loads(meta.read_text())
    assert m["source"] == "generated" and m["note"] == H.NOTE and m["seed"] == 3
    assert m["params"]["planner"]["samples"] == TINY["samples"] and m["params"]["episode_steps"] == STEPS
    assert m["sha256"][train.name] == pio.sha256_file(train)
    assert m["sha256"][val.name] == pio.sha256_file(val)
    assert m["wall_time_s"] >= 0 and m["partial"] is False
    assert m["behaviour_stats"]["transitions"] == STEPS
    assert m["generator_version"] == m["params"]["generator_version"] == 2 and "GLIBC_TUNABLES" in m["libm"]


def test_recorded_actions_reproduce_next_qpos(tiny):
    out, _ = tiny
    raw = np.load(out / f"{NAME}.npz")
    env = H.make_env("humanoidmaze-medium-v0", STEPS)
    env.reset(seed=0)
    u = env.unwrapped
    errs = []
    for t in range(STEPS - 1):
        u.set_state(raw["qpos"][t].astype(np.float64), raw["qvel"][t].astype(np.float64))
        _, _, _, _, info = env.step(raw["actions"][t])
        errs.append(np.abs(info["qpos"] - raw["qpos"][t + 1]).max())
        # The observation recorded with a state is the env's observation of that state.
        u.set_state(raw["qpos"][t].astype(np.float64), raw["qvel"][t].astype(np.float64))
        np.testing.assert_allclose(u.get_ob()[:2], raw["observations"][t][:2], atol=1e-5)
    # float32 storage of the start state is the only source of error: one step stays tiny.
    assert max(errs) < 1e-4, errs
    # A wrong action does not reproduce it, so the check has teeth.
    u.set_state(raw["qpos"][5].astype(np.float64), raw["qvel"][5].astype(np.float64))
    _, _, _, _, info = env.step(-raw["actions"][5])
    assert np.abs(info["qpos"] - raw["qpos"][6]).max() > 1e-3
    env.close()


def _generate_cmd(out):
    code = (f"import pathlib; from probe.data.generate.humanoid import generate; "
            f"generate({NAME!r}, pathlib.Path({str(out)!r}), seed=5, episodes=2, episode_steps={STEPS}, "
            f"workers=1, progress=False, planner={TINY!r})")
    return [sys.executable, "-c", code]


@pytest.mark.slow
def test_resume_after_interruption_equals_uninterrupted(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    H.generate(NAME, a, seed=5, episodes=2, episode_steps=STEPS, workers=1, progress=False, planner=TINY)
    # Interrupt a run once its first episode is on disk.
    proc = subprocess.Popen(_generate_cmd(b), start_new_session=True, cwd=os.getcwd())
    work = b / f"{NAME}.work"
    deadline = time.time() + 60
    while not (work / "train_00000.npz").exists() and time.time() < deadline and proc.poll() is None:
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    assert (work / "train_00000.npz").exists()
    assert not (b / f"{NAME}.npz").exists()
    H.generate(NAME, b, seed=5, episodes=2, episode_steps=STEPS, workers=1, progress=False, planner=TINY)
    for suffix in ("", "-val"):
        za, zb = np.load(a / f"{NAME}{suffix}.npz"), np.load(b / f"{NAME}{suffix}.npz")
        for k in H.OGBENCH_KEYS:
            np.testing.assert_array_equal(za[k], zb[k], err_msg=k)
    assert not list(work.glob("*.tmp*")), "no temp files left after resume"


def test_resume_with_other_parameters_is_refused(tiny):
    out, _ = tiny
    with pytest.raises(ProbeError, match="different parameters"):
        H.generate(NAME, out, seed=4, episodes=1, episode_steps=STEPS, workers=1, progress=False, planner=TINY)


def test_bad_names_are_usage_errors(tmp_path):
    with pytest.raises(ProbeError):
        H.generate("humanoidmaze-medium-stitch-v0", tmp_path, seed=0, episodes=1, episode_steps=STEPS)
    with pytest.raises(ProbeError):
        H.generate(NAME, tmp_path, seed=0, episodes=1, episode_steps=STEPS, planner=dict(bogus=1))


def test_episode_plan_interleaves_validation():
    plan = H.episode_plan(30, 3)
    assert len(plan) == 33 and plan.count(("val", 0)) == 1
    assert plan.index(("val", 0)) == 10 and plan[-1] == ("val", 2)
    assert sorted(i for s, i in plan if s == "train") == list(range(30))


def test_a_resumed_generation_removes_the_temp_file_of_a_killed_write(tmp_path):
    """A worker killed between its temp file and the rename leaves ``.<episode>.<hex>.tmp``; the resumed run
    (same parameters) removes it, and a run with other parameters is refused with the work dir untouched."""
    from probe.data.generate.episodes import open_work

    work = tmp_path / f"{NAME}.work"
    open_work(work, {"seed": 5})
    stale = work / ".train_00001.npz.bc978989b9e0.tmp"
    stale.write_bytes(b"half an episode")
    with pytest.raises(ProbeError, match="different parameters"):
        open_work(work, {"seed": 6})
    assert stale.exists()
    open_work(work, {"seed": 5})
    assert not stale.exists() and (work / "params.json").exists()
