"""Checkpoints never run code: a crafted pickle is refused by every command that reads runs.

The crafted checkpoint's pickle, if unpickled by the unsafe loader, would create a marker
file. Each command must exit 2 with one line naming the refused checkpoint, and the marker
must never appear. An env id from a run's config is accepted only from OGBench's list.
"""

from __future__ import annotations

import json
import shutil

import pytest
import torch

from probe.cli.main import main
from probe.core.errors import ProbeError
from probe.envs import ids as envs
from probe.training.runs import load_checkpoint

HUMANOID = "humanoidmaze-medium-navigate-v0"


class _Payload:
    """Pickles to a call that creates ``marker`` (what an attacker's checkpoint would do)."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (open, (self.marker, "w"))


def _plant(run_dir, marker):
    """Replace a run's checkpoint with a crafted one whose unpickling would create ``marker``."""
    run_dir.mkdir(parents=True, exist_ok=True)
    torch.save({"format": 2, "model": _Payload(marker), "meta": "{}"}, run_dir / "checkpoint.pt")


def _one_line_refusal(capsys, rc):
    err = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert rc == 2, err
    assert len(err) == 1 and "refused checkpoint" in err[0] and "Traceback" not in err[0], err


def test_crafted_checkpoint_is_refused_by_the_loader(tmp_path):
    marker = tmp_path / "pwned"
    _plant(tmp_path / "run", marker)
    with pytest.raises(ProbeError, match="refused checkpoint"):
        load_checkpoint(tmp_path / "run" / "checkpoint.pt")
    assert not marker.exists()


def test_old_format_checkpoint_with_plain_fields_still_loads(tmp_path):
    """Format 1 (rng, step and config inside the pickle) loads when the safe loader accepts it."""
    import numpy as np

    rng = np.random.default_rng(3)
    old = {"format": 1, "model": {"w": torch.ones(2)}, "optimizer": {"state": {}, "param_groups": []},
           "rng": rng.bit_generator.state, "step": 7,
           "config": {"method": "carl", "k": 5, "stride": 1, "obs_dim": 2, "action_dim": 2}}
    torch.save(old, tmp_path / "checkpoint.pt")
    ckpt = load_checkpoint(tmp_path / "checkpoint.pt")
    assert ckpt["step"] == 7 and ckpt["rng"] == rng.bit_generator.state and ckpt["config"]["k"] == 5


def test_every_command_that_reads_runs_refuses_a_crafted_checkpoint(tmp_path, tiny_pointmaze, tiny_runs, capsys):
    marker = tmp_path / "pwned"
    name = tiny_pointmaze.name.removesuffix(".npz")
    tiny = ["--steps", "20", "--batch-size", "32", "--k", "10", "--no-progress"]

    # train-ablations resume and probe umap read <out>/<dataset>/<method>/seed0
    runs = tmp_path / "runs"
    shutil.copytree(tiny_runs, runs)
    _plant(runs / name / "carl" / "seed0", marker)
    rc = main(["train-ablations", "--dataset", str(tiny_pointmaze), "--methods", "carl", "--out", str(runs)] + tiny)
    _one_line_refusal(capsys, rc)
    rc = main(["umap", "--dataset", str(tiny_pointmaze), "--methods", "carl", "--out", str(runs), "--no-progress"])
    _one_line_refusal(capsys, rc)

    # probe train resume, probe eval
    agent_dir = tmp_path / "agents" / name / "hiql" / "seed0"
    _plant(agent_dir, marker)
    rc = main(["train", "--agent", "hiql", "--dataset", str(tiny_pointmaze), "--out", str(tmp_path / "agents"),
               "--steps", "5", "--batch-size", "16", "--no-progress"])
    _one_line_refusal(capsys, rc)
    rc = main(["eval", str(agent_dir), "--episodes", "1", "--no-progress"])
    _one_line_refusal(capsys, rc)

    # probe neighbours reads the humanoid runs (shipped sample)
    _plant(tmp_path / "hruns" / HUMANOID / "carl" / "seed0", marker)
    rc = main(["neighbours", "--reference", "backward-walk", "--methods", "carl", "--out", str(tmp_path / "hruns"),
               "--no-video", "--no-progress"])
    _one_line_refusal(capsys, rc)

    # probe rooms resumes its agents' runs
    _plant(tmp_path / "rooms" / "rooms5" / "hiql" / "seed0", marker)
    rc = main(["rooms", "--rooms", "5", "--agents", "hiql", "--steps", "5", "--out", str(tmp_path / "rooms"),
               "--no-progress"])
    _one_line_refusal(capsys, rc)
    assert not marker.exists()


def test_env_id_from_a_run_config_must_be_a_known_ogbench_id(tmp_path, tiny_pointmaze, capsys):
    """`this:Zen-v0` would make gymnasium import the module ``this`` (printing the Zen of Python)."""
    with pytest.raises(ProbeError, match="unknown OGBench env id"):
        envs.make_env("this:Zen-v0")
    assert envs.check_env_id("pointmaze-medium-v0") == "pointmaze-medium-v0"
    name = tiny_pointmaze.name.removesuffix(".npz")
    out = tmp_path / "agents"
    assert main(["train", "--agent", "hgcbc", "--dataset", str(tiny_pointmaze), "--out", str(out), "--steps", "2",
                 "--batch-size", "16", "--no-progress"]) == 0
    run = out / name / "hgcbc" / "seed0"
    ckpt = load_checkpoint(run / "checkpoint.pt")
    from probe.training.runs import save_checkpoint

    save_checkpoint(run / "checkpoint.pt", ckpt["model"], ckpt["optimizer"], ckpt["rng"], ckpt["step"],
                    dict(ckpt["config"], env_name="this:Zen-v0"))
    cfg = json.loads((run / "config.json").read_text())
    (run / "config.json").write_text(json.dumps(dict(cfg, env_name="this:Zen-v0")))
    capsys.readouterr()
    rc = main(["eval", str(run), "--episodes", "1", "--no-progress"])
    captured = capsys.readouterr()
    assert rc == 2 and "unknown OGBench env id" in captured.err
    assert "Beautiful is better than ugly" not in captured.out + captured.err
