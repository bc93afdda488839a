"""A sweep run from a folder that holds a ``probe`` package: the trials' Ray workers never import it
(Ray puts the directory ``ray.init`` runs in on every worker's sys.path)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from support import agent_sweep_spec

DATASET = "pointmaze-medium-navigate-v0"


def _plant(folder: Path, marker: Path) -> None:
    """A ``probe`` package in ``folder`` whose import appends the importing pid to ``marker``."""
    (folder / "probe").mkdir(parents=True)
    (folder / "probe" / "__init__.py").write_text(
        f"import os\nwith open({str(marker)!r}, 'a') as f:\n    f.write(f'{{os.getpid()}}\\n')\n")


@pytest.mark.slow
def test_planted_probe_in_the_cwd_never_runs_in_a_sweep_worker(tmp_path, tiny_pointmaze):
    cwd, marker = tmp_path / "folder", tmp_path / "MARK"
    _plant(cwd, marker)
    # the plant works: a plain `import probe` from that folder runs it
    subprocess.run([sys.executable, "-c", "import probe"], cwd=cwd, check=True, timeout=60)
    assert marker.read_text().strip().isdigit()
    marker.unlink()
    (cwd / "spec.toml").write_text(agent_sweep_spec("planted", tiny_pointmaze, "runs", steps=20, eval_every=20))
    # -P keeps the folder off the driver's own sys.path (as the `probe` console script does)
    proc = subprocess.run([sys.executable, "-P", "-m", "probe", "sweep", "spec.toml", "--workers", "1"],
                          cwd=cwd, capture_output=True, text=True, timeout=600,
                          env=dict(os.environ, OMP_NUM_THREADS="1"))
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "1/1 trials done" in proc.stdout and "Traceback" not in proc.stdout + proc.stderr
    assert not marker.exists(), f"the planted package ran in pid(s) {marker.read_text().split()}"
    # the spec's relative `out` is still the folder's: trials got absolute paths
    record = json.loads((cwd / "runs" / DATASET / "hgcbc" / "seed0" / "trial.json").read_text())
    assert record["status"] == "done" and record["resumed_from_step"] == 0
    assert Path(record["run_dir"]) == cwd / "runs" / DATASET / "hgcbc" / "seed0"


@pytest.mark.slow
def test_a_killed_local_sweep_leaves_no_private_working_directory(tmp_path, tiny_pointmaze):
    """The local instance's raylet runs in the sweep's private empty directory (not the folder the sweep ran
    from); after a SIGKILL of the sweep, the reaper removes it with Ray's processes."""
    import signal
    import time

    import psutil

    cwd = tmp_path / "folder"
    cwd.mkdir()
    (cwd / "spec.toml").write_text(agent_sweep_spec("long", tiny_pointmaze, "runs", steps=100000, eval_every=100000))
    proc = subprocess.Popen([sys.executable, "-P", "-m", "probe", "sweep", "spec.toml", "--workers", "1"], cwd=cwd,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True,
                            env=dict(os.environ, OMP_NUM_THREADS="1"))
    private = None
    try:
        deadline = time.monotonic() + 300
        while private is None and time.monotonic() < deadline and proc.poll() is None:
            for p in psutil.Process(proc.pid).children(recursive=True):
                try:
                    if "raylet" in p.name() and (cwd / "runs").exists():
                        private = Path(p.cwd())
                except psutil.Error:
                    pass
            time.sleep(0.5)
        assert private is not None, "no raylet started"
        assert private != cwd and private.name.startswith("probe-ray-cwd-") and not any(private.iterdir())
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
        deadline = time.monotonic() + 20
        while private.exists() and time.monotonic() < deadline:
            time.sleep(0.2)
        assert not private.exists()
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
