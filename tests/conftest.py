"""Shared fixtures: tiny real datasets and runs, generated once per test session."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

# MuJoCo picks its GL backend when first imported (during collection): set it before that.
os.environ.setdefault("MUJOCO_GL", "egl")

TINY_EPISODES = 6  # pointmaze train episodes of the tiny dataset (+1 val)
TINY_EPISODE_STEPS = 300
TINY_STEPS = 60  # training steps of the tiny runs
TINY_BATCH = 64


@pytest.fixture(autouse=True, scope="session")
def _isolated_data_dirs(tmp_path_factory):
    """Keep tests away from the user's ~/.cache/probe and ~/.ogbench."""
    home = tmp_path_factory.mktemp("home")
    old = {k: os.environ.get(k) for k in ("PROBE_DATA", "HOME", "MUJOCO_GL")}
    os.environ["PROBE_DATA"] = str(home / "probe-data")
    os.environ["HOME"] = str(home)
    os.environ.setdefault("MUJOCO_GL", "egl")
    yield
    for k, v in old.items():
        if v is None:
            os.environ.pop(k, None)
        else:
            os.environ[k] = v


@pytest.fixture(scope="session")
def tiny_pointmaze(tmp_path_factory) -> Path:
    """Train file of a tiny pointmaze dataset made by the real generator (val file beside it)."""
    from probe.data.generate import run_generator

    out = tmp_path_factory.mktemp("pointmaze")
    paths = run_generator("pointmaze-medium-navigate-v0", out, seed=0, episodes=TINY_EPISODES,
                          episode_steps=TINY_EPISODE_STEPS, progress=False)
    return paths[0]


@pytest.fixture(scope="session")
def tiny_runs(tmp_path_factory, tiny_pointmaze) -> Path:
    """A runs directory with all four methods trained briefly on the tiny dataset (k = 10)."""
    from probe.cli.main import main

    out = tmp_path_factory.mktemp("runs")
    rc = main(["train-ablations", "--dataset", str(tiny_pointmaze), "--steps", str(TINY_STEPS),
               "--batch-size", str(TINY_BATCH), "--k", "10", "--out", str(out), "--no-progress"])
    assert rc == 0
    return out


@pytest.fixture(scope="session")
def humanoid_file(tmp_path_factory) -> Path:
    """The tiny humanoid train file of tests/test_neighbours_data.py (val file beside it)."""
    from test_neighbours_data import tiny_humanoid_file

    return tiny_humanoid_file(tmp_path_factory)


@pytest.fixture(scope="session")
def humanoid_runs(tmp_path_factory) -> Path:
    """A runs directory with CARL trained briefly on the tiny humanoid file."""
    from test_neighbours_data import tiny_humanoid_runs

    return tiny_humanoid_runs(tmp_path_factory)


def pytest_configure(config):
    """One torch thread: tiny networks gain nothing from two, and oversubscribed spin-waits hurt."""
    import torch

    torch.set_num_threads(1)


# Skips that CI accepts: the CUDA tests (no GPU there).
CI_ALLOWED_SKIPS = ("cuda",)


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    """In CI (``CI=true``), a skip whose reason is not in :data:`CI_ALLOWED_SKIPS` fails: CI installs
    every tool the tests drive (Chromium, Mesa's Vulkan driver), so a missing one is a broken CI."""
    outcome = yield
    report = outcome.get_result()
    if os.environ.get("CI") != "true" or not report.skipped or hasattr(report, "wasxfail"):
        return
    reason = report.longrepr[2] if isinstance(report.longrepr, tuple) else str(report.longrepr)
    if not any(allowed in reason.lower() for allowed in CI_ALLOWED_SKIPS):
        report.outcome = "failed"
        report.longrepr = f"skipped in CI, where only the CUDA tests may skip: {reason}"
