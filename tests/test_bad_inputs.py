"""Bad input, as a table of cases x commands.

Every case runs ``probe.cli.main`` in-process and asserts README's promise: exit code 2, one
line on stderr naming the problem, no traceback, and every file already in the output tree
byte-identical (its sha256) afterwards. ``<run>/.lock`` is left out of that comparison: it is
the run directory's lock file, rewritten with the holder's pid by whoever takes it.

The interruption, concurrency and listener tests at the end run real processes.
"""

from __future__ import annotations

import errno
import io
import json
import os
import signal
import socket
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest
import torch

from probe.cli.main import main
from probe.core import io as pio

ROOT = Path(__file__).resolve().parent.parent
NAME = "pointmaze-medium-navigate-v0"
N = 40  # steps of the small hand-made datasets: two trajectories of 20
TRAIN_A = ["--methods", "carl", "--steps", "2", "--batch-size", "8", "--k", "5", "--jobs", "1", "--no-progress"]
TRAIN = ["--agent", "hgcbc", "--steps", "2", "--batch-size", "8", "--no-progress"]


# Small networks and a checkpoint every 20 steps (in the child process and in this one), so that
# an interrupted run has a checkpoint to resume from within a second.
FAST = dict(checkpoint_interval=20, eval_interval=20, phi_hidden=(32,), psi_hidden=(32,), head_hidden=(32,),
            rep_dim=8, actor_hidden=(32,), value_hidden=(32,))
_FAST_MAIN = ("import sys; from probe.config import defaults as config; "
              "[d.update({k: v for k, v in %r.items() if k in d or k in ('phi_hidden', 'rep_dim')}) "
              "for d in (config.COMMON, config.HIQL_COMMON)]; "
              "from probe.cli.main import main; sys.exit(main(sys.argv[1:]))")



@pytest.fixture(scope="module", autouse=True)
def fast():
    """The FAST settings in this process for the whole module (what the child processes run with):
    small checkpoints to hash, quick steps."""
    from probe.config import defaults as config

    with pytest.MonkeyPatch.context() as mp:
        for d in (config.COMMON, config.HIQL_COMMON):
            for k, v in FAST.items():
                if k in d or k in ("phi_hidden", "rep_dim"):
                    mp.setitem(d, k, v)
        yield


# ---------------------------------------------------------------- helpers

def snapshot(*roots: Path) -> dict[str, str]:
    """sha256 of every file under ``roots`` (lock files excepted)."""
    out = {}
    for root in roots:
        root = Path(root)
        files = ([root] if root.is_file() else
                 (sorted(p for p in root.rglob("*") if p.is_file()) if root.exists() else []))
        for p in files:
            if p.name != ".lock":
                out[str(p)] = pio.sha256_file(p)
    return out


def refused(capsys, argv: list[str], expect: str, *watch: Path) -> str:
    """Run the CLI; assert exit 2, one stderr line containing ``expect``, no traceback, ``watch`` unchanged."""
    before = snapshot(*watch)
    capsys.readouterr()
    rc = main(argv)
    err = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert rc == 2, (rc, err)
    assert len(err) == 1, err
    assert "Traceback" not in err[0] and expect in err[0], err
    after = snapshot(*watch)
    assert {k: v for k, v in after.items() if k in before} == before, "a file already there was changed"
    return err[0]


def arrays(n: int = N, obs_dim: int = 2, act_dim: int = 2) -> dict:
    """A valid pointmaze-shaped dataset: two trajectories of n / 2 steps."""
    rng = np.random.default_rng(0)
    term = np.zeros(n, bool)
    term[[n // 2 - 1, n - 1]] = True
    return dict(observations=rng.random((n, obs_dim), np.float32), actions=rng.random((n, act_dim), np.float32) * 2 - 1,
                terminals=term, qpos=rng.random((n, 2), np.float32), qvel=rng.random((n, 2), np.float32))


def small_carl_run(root: Path) -> dict:
    """A small hand-made dataset (and its -val file) in ``root/data`` and one carl run trained on it for two steps
    in ``root/runs``: ``{"data", "runs", "run"}``."""
    data = root / "data"
    data.mkdir()
    np.savez(data / f"{NAME}.npz", **arrays())
    np.savez(data / f"{NAME}-val.npz", **arrays())
    out = root / "runs"
    assert main(["train-ablations", "--dataset", str(data / f"{NAME}.npz"), "--out", str(out), *TRAIN_A]) == 0
    return {"data": data / f"{NAME}.npz", "runs": out, "run": out / NAME / "carl" / "seed0"}


def npz_with_header_rows(path: Path, rows: int) -> None:
    """An npz whose observations header claims ``rows`` rows (the data is tiny)."""
    good = arrays()
    with zipfile.ZipFile(path, "w") as z:
        for key, value in good.items():
            buf = io.BytesIO()
            if key == "observations":
                np.lib.format.write_array_header_1_0(buf, {"descr": "<f4", "fortran_order": False, "shape": (rows, 2)})
                buf.write(value.tobytes())
            else:
                np.save(buf, value)
            z.writestr(f"{key}.npy", buf.getvalue())


def _text_file(path: Path, a: dict) -> Path:
    path.write_text("observations,actions\n1,2\n")
    return path


def _npy_under_npz_name(path: Path, a: dict) -> Path:
    np.save(open(path, "wb"), a["observations"])
    return path


def _directory(path: Path, a: dict) -> Path:
    path.mkdir()
    return path


def _header_claims_1e12_rows(path: Path, a: dict) -> Path:
    npz_with_header_rows(path, 10**12)
    return path


def _truncated_zip(path: Path, a: dict) -> Path:
    np.savez(path, **a)
    path.write_bytes(path.read_bytes()[:-100])
    return path


# The cases written as a file of their own (not an npz of the arrays): case -> (path, arrays) -> the path to pass.
RAW_DATASETS = {
    "text_file": _text_file,
    "npy_under_npz_name": _npy_under_npz_name,
    "directory": _directory,
    "missing_path": lambda path, a: path.parent / "nope.npz",
    "header_claims_1e12_rows": _header_claims_1e12_rows,
    "truncated_zip": _truncated_zip,
}


def _drop_actions(a: dict) -> None:
    del a["actions"]


def _set(key: str, value):
    """An edit that replaces array ``key`` by ``value(arrays)``."""
    def edit(a: dict) -> None:
        a[key] = value(a)

    return edit


def _set_item(key: str, index, value):
    """An edit that writes ``value`` at ``index`` of array ``key``."""
    def edit(a: dict) -> None:
        a[key][index] = value

    return edit


# The cases saved as an npz of the arrays: case -> an edit of the arrays in place, returning the -val.npz to write
# beside them (arrays, "corrupt" or None for none).
ARRAY_EDITS = {
    "missing_key": _drop_actions,
    "length_mismatch": _set("actions", lambda a: a["actions"][:-1]),
    "obs_width": _set("observations", lambda a: np.zeros((N, 3), np.float32)),
    "action_width": _set("actions", lambda a: np.zeros((N, 5), np.float32)),
    "qpos_width": _set("qpos", lambda a: np.zeros((N, 7), np.float32)),
    "val_width": lambda a: arrays(obs_dim=4),
    "corrupt_val": lambda a: "corrupt",
    "all_terminals_zero": _set_item("terminals", slice(None), False),
    "cut_off_file": _set_item("terminals", -1, False),
    "object_dtype": _set("actions", lambda a: np.array([object()] * N, dtype=object)),
    "complex": _set("observations", lambda a: a["observations"].astype(np.complex64)),
    "absurd_values": _set_item("observations", (3, 0), 1e30),
    "nan": _set_item("observations", (5, 1), np.nan),
    "wrong_rank": _set("actions", lambda a: a["actions"][:, 0]),
    "string_dtype": _set("observations", lambda a: np.array([["a", "b"]] * N)),
    "metadata_list": lambda a: None,
    "val_from_another_generation": lambda a: None,
}


def _val_from_another_generation(path: Path, val_path: Path) -> None:
    np.savez(val_path, **arrays())
    sha = {path.name: pio.sha256_file(path), val_path.name: "0" * 64}
    path.with_name(f"{NAME}.meta.json").write_text(json.dumps({"source": "generated", "sha256": sha}))


# What a case writes after its npz and -val.npz: case -> (path, val_path) -> None.
AFTER_SAVE = {
    "metadata_list": lambda path, val_path: path.with_name(f"{NAME}.meta.json").write_text("[1, 2]"),
    "val_from_another_generation": _val_from_another_generation,
}


def make_dataset(case: str, d: Path) -> Path:
    """Write the bad dataset of ``case`` into directory ``d``; return the path to pass."""
    d.mkdir(parents=True, exist_ok=True)
    path = d / f"{NAME}.npz"  # an OGBench name: every command knows its family
    a = arrays()
    if case in RAW_DATASETS:
        return RAW_DATASETS[case](path, a)
    if case not in ARRAY_EDITS:
        raise AssertionError(case)
    val = ARRAY_EDITS[case](a)
    np.savez(path, **a)
    val_path = path.with_name(f"{NAME}-val.npz")
    if val == "corrupt":
        val_path.write_bytes(b"PK\x03\x04 not a zip")
    elif val is not None:
        np.savez(val_path, **val)
    if case in AFTER_SAVE:
        AFTER_SAVE[case](path, val_path)
    return path


DATASET_CASES = {
    "text_file": "not an npz file",
    "npy_under_npz_name": "not an npz file",
    "directory": "is a directory",
    "missing_path": "not found",
    "header_claims_1e12_rows": "claims 1000000000000 rows",
    "truncated_zip": "not a readable npz",
    "missing_key": "missing keys ['actions']",
    "length_mismatch": "actions has 39 rows but observations has 40",
    "obs_width": "observations has shape (40, 3), but pointmaze expects (steps, 2)",
    "action_width": "actions has shape (40, 5), but pointmaze expects (steps, 2)",
    "qpos_width": "qpos has shape (40, 7), but pointmaze expects (steps, 2)",
    "val_width": "-val.npz: observations has shape (40, 4)",
    "corrupt_val": "-val.npz: not a readable npz",
    "all_terminals_zero": "every terminal is 0",
    "cut_off_file": "last terminal is 0",
    "object_dtype": "pickled (object) data",
    "complex": "complex dtype",
    "absurd_values": "beyond 1e+06",
    "nan": "non-finite",
    "wrong_rank": "actions has shape (40,), but pointmaze expects (steps, 2)",
    "string_dtype": "non-numeric dtype",
    "metadata_list": "expected a JSON object, found a list",
    "val_from_another_generation": "not from one generation",
}


def dataset_argv(command: str, path: Path, out: Path, runs: Path) -> list[str]:
    """The argv of ``command`` reading the dataset ``path`` (all pointmaze-family); umap reads ``runs``."""
    common = ["--env", "pointmaze", "--dataset", str(path), "--out", str(out)]
    return {
        "train-ablations": ["train-ablations", *common, *TRAIN_A],
        "train": ["train", *common, *TRAIN],
        "umap": ["umap", "--dataset", str(path), "--out", str(runs), "--dest", str(out), "--methods", "carl",
                 "--no-progress"],
        "replay": ["replay", "index:0", *common, "--k", "5", "--no-video"],
        "neighbours": ["neighbours", "--reference", "index:0", *common, "--no-video", "--no-progress"],
        "data-info": ["data", "info", str(path)],
    }[command]


DATASET_COMMANDS = ("train-ablations", "train", "umap", "replay", "neighbours", "data-info")


@pytest.mark.parametrize("command", DATASET_COMMANDS)
@pytest.mark.parametrize("case", sorted(DATASET_CASES))
def test_bad_dataset(capsys, tmp_path, small, case, command):
    """Each bad dataset file, through every command that reads datasets: refused before any run directory exists."""
    path = make_dataset(case, tmp_path / "data")
    out = tmp_path / "runs"
    out.mkdir()
    (out / "keep.txt").write_text("already here")
    refused(capsys, dataset_argv(command, path, out, small["runs"]), DATASET_CASES[case], tmp_path, small["runs"])
    assert [p.name for p in out.iterdir()] == ["keep.txt"], "a run directory was made for a refused dataset"


def test_widths_of_an_env_named_dataset_in_data_info(capsys, tmp_path):
    """A file named like an OGBench dataset is checked against that family's widths by data info too."""
    a = arrays(obs_dim=5)
    path = tmp_path / "pointmaze-medium-navigate-v0.npz"
    np.savez(path, **a)
    refused(capsys, ["data", "info", str(path)], "pointmaze expects (steps, 2)", tmp_path)


def test_humanoid_widths_are_checked_for_qpos(capsys, tmp_path):
    """A pointmaze file passed as a humanoidmaze dataset (neighbours' default env) is refused by width."""
    path = tmp_path / "mine.npz"  # a name of its own: the family is --env's (neighbours: humanoidmaze)
    np.savez(path, **arrays())
    refused(capsys, ["neighbours", "--reference", "index:0", "--dataset", str(path), "--out", str(tmp_path / "r"),
                     "--no-video", "--no-progress"], "humanoidmaze expects (steps, 69)", tmp_path)


def test_dotdot_dataset_name_stays_inside_out(tmp_path, capsys):
    """A file named ``...npz`` (name ``..``) must not write a run directory outside --out."""
    d = tmp_path / "data"
    d.mkdir()
    np.savez(d / "...npz", **arrays())
    out = tmp_path / "a" / "runs"
    assert main(["train-ablations", "--dataset", str(d / "...npz"), "--out", str(out), *TRAIN_A]) == 0
    made = [p for p in tmp_path.rglob("checkpoint.pt")]
    assert made and all(out in p.parents for p in made), made


# ---------------------------------------------------------------- runs and checkpoints

@pytest.fixture(scope="module")
def small(tmp_path_factory):
    """A small pointmaze dataset and, under ``runs``, carl and multi-action-idm runs (2 steps) and an hgcbc agent."""
    root = tmp_path_factory.mktemp("small")
    data = root / "pointmaze-medium-navigate-v0.npz"
    np.savez(data, **arrays(200))
    np.savez(root / "pointmaze-medium-navigate-v0-val.npz", **arrays(200))
    runs = root / "runs"
    assert main(["train-ablations", "--dataset", str(data), "--out", str(runs), "--methods", "carl,multi-action-idm",
                 "--steps", "2", "--batch-size", "8", "--k", "5", "--jobs", "1", "--no-progress"]) == 0
    agents = root / "agents"
    assert main(["train", "--dataset", str(data), "--out", str(agents), *TRAIN]) == 0
    return {"data": data, "runs": runs, "agents": agents, "name": "pointmaze-medium-navigate-v0"}


class _Payload:
    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (open, (self.marker, "w"))


class _Crafting:
    """One checkpoint to craft: its path ``good``, its bytes and loaded contents, another method's ``other``."""

    def __init__(self, good: Path, other: Path, marker: Path):
        from probe.training.runs import load_checkpoint

        self.good, self.other, self.marker = good, other, marker
        self.raw = good.read_bytes()
        self.ck = load_checkpoint(good)
        self.cfg = self.ck["config"]

    def save(self, **changes):
        """Save the checkpoint the normal way, with ``changes`` to its fields."""
        from probe.training.runs import save_checkpoint

        ck = self.ck
        fields = dict(model=ck["model"], optimizer_state=ck["optimizer"], rng_state=ck["rng"], step=ck["step"],
                      cfg=self.cfg)
        fields.update(changes)
        save_checkpoint(self.good, fields["model"], fields["optimizer_state"], fields["rng_state"], fields["step"],
                        fields["cfg"])

    def save_meta(self, meta):
        """Save the checkpoint's model and optimizer with the hand-made ``meta``."""
        ck = self.ck
        torch.save({"format": 2, "model": ck["model"], "optimizer": ck["optimizer"], "meta": json.dumps(meta)},
                   self.good)


def _unknown_method(c: _Crafting) -> None:
    c.save(cfg=dict(c.cfg, method="byol", agent=None) if not c.cfg.get("agent") else dict(c.cfg, agent="sac"))


def _nan_weights(c: _Crafting) -> None:
    model = {k: (v.clone().fill_(float("nan")) if v.is_floating_point() else v) for k, v in c.ck["model"].items()}
    c.save(model=model)


# case -> what it does to the checkpoint
CRAFTS = {
    "truncated": lambda c: c.good.write_bytes(c.raw[: len(c.raw) // 2]),
    "random_bytes": lambda c: c.good.write_bytes(np.random.default_rng(0).bytes(4096)),
    "pickle_payload": lambda c: torch.save({"format": 2, "model": _Payload(c.marker), "meta": "{}"}, c.good),
    "missing_config": lambda c: c.save_meta({"rng": c.ck["rng"], "step": c.ck["step"]}),
    "bad_rng": lambda c: c.save_meta({"rng": "nope", "step": c.ck["step"], "config": c.cfg}),
    "missing_rng": lambda c: c.save_meta({"step": c.ck["step"], "config": c.cfg}),
    "string_step": lambda c: c.save_meta({"rng": c.ck["rng"], "step": "2", "config": c.cfg}),
    "negative_step": lambda c: c.save_meta({"rng": c.ck["rng"], "step": -3, "config": c.cfg}),
    "config_without_k": lambda c: c.save(cfg={k: v for k, v in c.cfg.items() if k != "k"}),
    "unknown_method": _unknown_method,
    "nan_weights": _nan_weights,
    "other_method": lambda c: c.good.write_bytes(c.other.read_bytes()),
    "other_env": lambda c: c.save(cfg=dict(c.cfg, dataset="humanoidmaze-medium-navigate-v0", obs_dim=69,
                                           action_dim=21)),
}


def craft(case: str, good: Path, other: Path, marker: Path) -> None:
    """Replace checkpoint ``good`` by the crafted checkpoint of ``case`` (``other``: another method's)."""
    c = _Crafting(good, other, marker)
    if case not in CRAFTS:
        raise AssertionError(case)
    CRAFTS[case](c)


CHECKPOINT_CASES = {
    "truncated": "corrupt checkpoint",
    "random_bytes": "checkpoint",
    "pickle_payload": "refused checkpoint",
    "missing_config": "missing or malformed config",
    "bad_rng": "RNG state is missing or malformed",
    "missing_rng": "RNG state is missing or malformed",
    "string_step": "step '2' is not a non-negative integer",
    "negative_step": "step -3 is not a non-negative integer",
    "config_without_k": "config k is None, expected a positive integer",
    "unknown_method": "unknown",
    "nan_weights": "non-finite values",
    "other_method": "not 'carl' as its directory says",
    "other_env": "humanoidmaze",
}


# every (case, command) pair but another method's checkpoint through the agent commands: the fixture trains one
# agent, so there is no other agent run to swap in (the method case is covered by the encoders)
CHECKPOINT_RUNS = [(case, command) for case in sorted(CHECKPOINT_CASES)
                   for command in ("train-ablations", "umap", "train", "eval")
                   if not (case == "other_method" and command in ("train", "eval"))]


@pytest.mark.parametrize("case,command", CHECKPOINT_RUNS)
def test_bad_checkpoint(capsys, tmp_path, small, case, command):
    """Each crafted or foreign checkpoint in a run directory, through every command that reads runs; never unpickled."""
    import shutil

    marker = tmp_path / "pwned"
    name = small["name"]
    if command in ("train-ablations", "umap"):
        out = tmp_path / "runs"
        shutil.copytree(small["runs"], out)
        run = out / name / "carl" / "seed0"
        other = out / name / "multi-action-idm" / "seed0" / "checkpoint.pt"
        argv = {"train-ablations": ["train-ablations", "--dataset", str(small["data"]), "--out", str(out),
                                    *TRAIN_A[:2], "--steps", "4", *TRAIN_A[4:]],
                "umap": ["umap", "--dataset", str(small["data"]), "--out", str(out), "--methods", "carl",
                         "--per-direction", "4", "--probe", "dataset", "--no-progress"]}[command]
    else:
        out = tmp_path / "agents"
        shutil.copytree(small["agents"], out)
        run = out / name / "hgcbc" / "seed0"
        other = None
        argv = {"train": ["train", "--dataset", str(small["data"]), "--out", str(out), *TRAIN[:2], "--steps", "4",
                          *TRAIN[4:]],
                "eval": ["eval", str(run), "--episodes", "1", "--no-progress"]}[command]
    craft(case, run / "checkpoint.pt", other, marker)
    refused(capsys, argv, CHECKPOINT_CASES[case], out)
    assert not marker.exists()


def test_stale_temp_file_of_a_killed_write_is_removed(small, tmp_path):
    """A temp file left by a SIGKILL during a checkpoint write is removed when the run is next locked."""
    import shutil

    out = tmp_path / "runs"
    shutil.copytree(small["runs"], out)
    run = out / small["name"] / "carl" / "seed0"
    stale = run / ".checkpoint.pt.abc123.tmp"
    stale.write_bytes(b"half a checkpoint")
    assert main(["train-ablations", "--dataset", str(small["data"]), "--out", str(out), *TRAIN_A]) == 0
    assert not stale.exists()


def test_nan_weights_cache_and_wrong_width_cache_are_not_trusted(small, tmp_path):
    """An embedding cache full of NaN, or of another width, is recomputed even when its key matches."""
    import shutil

    from probe.analysis.embed import run_embeddings
    from probe.data import datasets

    out = tmp_path / "runs"
    shutil.copytree(small["runs"], out)
    run = out / small["name"] / "carl" / "seed0"
    data = datasets.load_dataset(small["data"])
    emb, info, _ = run_embeddings(run, data, "sha")
    assert not info["cached"]
    for bad in (np.full_like(emb, np.nan), np.zeros((len(emb), emb.shape[1] + 3), np.float32)):
        np.save(run / "embeddings.npy", bad)
        again, info, _ = run_embeddings(run, data, "sha")
        assert not info["cached"] and np.array_equal(again, emb)
    _, info, _ = run_embeddings(run, data, "sha")
    assert info["cached"]


def test_a_run_whose_loss_turns_nan_stops_and_keeps_its_last_good_checkpoint(tmp_path, capsys):
    """fit checks the logged window means (no per-step sync): the run stops with one line, exit 2."""
    from support import ToyTrainable, toy_data

    from probe.core.errors import ProbeError
    from probe.core.runtime import Runtime
    from probe.training.loop import TRAIN_LOG_INTERVAL, train
    from probe.training.runs import load_checkpoint

    class Toy(torch.nn.Module):
        def __init__(self):
            super().__init__()
            self.w = torch.nn.Parameter(torch.ones(2))
            self.calls = 0

        def loss(self, batch):
            self.calls += 1
            loss = (self.w ** 2).sum() * (float("nan") if self.calls > 2 * TRAIN_LOG_INTERVAL else 1.0)
            return loss, {"loss": loss.detach()}

    # a config that a checkpoint reader accepts (a known method, k, stride and sizes); the model is a toy
    cfg = dict(lr=1e-3, seed=0, steps=4 * TRAIN_LOG_INTERVAL, eval_interval=10**9, eval_batches=0,
               method="single-action-idm", k=1, stride=1, obs_dim=2, action_dim=2,
               checkpoint_interval=TRAIN_LOG_INTERVAL)
    with pytest.raises(ProbeError, match=r"training diverged at step 150: train_loss is nan.*step 100\) is kept"):
        train([cfg], [tmp_path / "run"], toy_data(2, 2), None, Runtime(progress=False),
              trainable=ToyTrainable(Toy(), lambda rng, *step: {}, identity_keys=("method",)))
    assert load_checkpoint(tmp_path / "run" / "checkpoint.pt")["step"] == 2 * TRAIN_LOG_INTERVAL


# ---------------------------------------------------------------- options

OPTION_CASES = [
    # (command argv after the fixture's dataset/out, expected message)
    ("train-ablations", ["--steps", "0"], "--steps: expected an integer in [1,"),
    ("train-ablations", ["--steps", "-5"], "--steps: expected an integer in [1,"),
    ("train-ablations", ["--batch-size", "0"], "--batch-size: expected an integer in [2,"),
    ("train-ablations", ["--k", "0"], "--k: expected an integer in [1,"),
    ("train-ablations", ["--k", "-1"], "--k: expected an integer in [1,"),
    ("train-ablations", ["--k", "5000"], "longer than every trajectory"),
    ("train-ablations", ["--temperature", "0"], "--temperature: expected a number > 0"),
    ("train-ablations", ["--temperature", "-1"], "--temperature: expected a number > 0"),
    ("train-ablations", ["--temperature", "nan"], "--temperature: expected a finite number"),
    ("train-ablations", ["--temperature", "inf"], "--temperature: expected a finite number"),
    ("train-ablations", ["--seeds", "a,b"], "--seeds: expected an integer, got 'a'"),
    ("train-ablations", ["--seeds", "-1"], "--seeds: expected an integer in [0,"),
    ("train-ablations", ["--seeds", "99999999999999999999"], "--seeds: expected an integer in [0,"),
    ("train-ablations", ["--methods", "byol"], "unknown method 'byol'"),
    ("train-ablations", ["--methods", "../../x"], "unknown method '../../x'"),
    ("train-ablations", ["--jobs", "0"], "--jobs: expected an integer in [1,"),
    ("train", ["--steps", "0"], "--steps: expected an integer in [1,"),
    ("train", ["--batch-size", "0"], "--batch-size: expected an integer in [2,"),
    ("train", ["--seed", "-1"], "--seed: expected an integer in [0,"),
    ("train", ["--agent", "sac"], "--agent: invalid choice"),
    ("umap", ["--seed", "-1"], "--seed: expected an integer in [0,"),
    ("umap", ["--per-direction", "0"], "--per-direction: expected an integer in [1,"),
    ("umap", ["--k", "0"], "--k: expected an integer in [1,"),
    ("umap", ["--run-seed", "x"], "--run-seed: expected an integer"),
    ("umap", ["--methods", "../../x"], "unknown method"),
    ("neighbours", ["--bin", "0"], "--bin: expected an integer in [1,"),
    ("neighbours", ["--bin", "-3"], "--bin: expected an integer in [1,"),
    ("neighbours", ["--bin", "lots"], "--bin: expected an integer, got 'lots'"),
    ("neighbours", ["--top", "0"], "--top: expected an integer in [1,"),
    ("neighbours", ["--references", "0"], "--references: expected an integer in [1,"),
    ("neighbours", ["--seed", "-2"], "--seed: expected an integer in [0,"),
    ("neighbours", ["--reference", "moonwalk"], "unknown reference 'moonwalk'"),
    ("neighbours", ["--methods", "../../x"], "unknown method '../../x'"),
    ("replay", ["index:abc"], "needs an integer T"),
    ("replay", ["index:-5"], "outside the dataset"),
    ("replay", ["index:99999999"], "outside the dataset"),
    ("replay", ["index:0", "--k", "0"], "--k: expected an integer in [1,"),
    ("replay", ["index:1000"], "last state of its trajectory"),
    ("eval", ["--temperature", "nan"], "--temperature: expected a finite number"),
    ("eval", ["--temperature", "-1"], "--temperature: expected a number >= 0"),
    ("eval", ["--episodes", "0"], "--episodes: expected an integer in [1,"),
    ("eval", ["--tasks", "a"], "--tasks: expected an integer"),
    ("eval", ["--seed", "-1"], "--seed: expected an integer in [0,"),
    ("eval", ["--video", "-1"], "--video: expected an integer in [0,"),
    ("rooms", ["--steps", "0"], "--steps: expected an integer in [1,"),
    ("rooms", ["--batch-size", "0"], "--batch-size: expected an integer in [2,"),
    ("rooms", ["--seed", "-1"], "--seed: expected an integer in [0,"),
    ("rooms", ["--agents", "sac"], "unknown agent 'sac'"),
    ("data-generate", ["--seed", "-1"], "--seed: expected an integer in [0,"),
    ("data-generate", ["--episodes", "0"], "--episodes: expected an integer in [1,"),
    ("data-generate", ["--episode-steps", "-1"], "--episode-steps: expected an integer in [1,"),
    ("sweep", ["--workers", "0"], "--workers: expected an integer in [1,"),
]


def option_argv(command: str, extra: list[str], small: dict, out: Path) -> list[str]:
    """``command`` on the fixture's data with ``extra`` options (writing under ``out``)."""
    data = ["--dataset", str(small["data"]), "--out", str(out)]
    run = small["agents"] / small["name"] / "hgcbc" / "seed0"
    if command == "train-ablations":
        return ["train-ablations", *data, *TRAIN_A, *extra]
    if command == "train":
        return ["train", *data, *TRAIN, *extra]
    if command == "umap":
        return ["umap", "--dataset", str(small["data"]), "--out", str(small["runs"]), "--dest", str(out),
                "--no-progress", *extra]
    if command == "neighbours":
        ref = [] if "--reference" in extra else ["--reference", "index:0"]
        return ["neighbours", *ref, "--env", "pointmaze", *data, "--no-video", "--no-progress", *extra]
    if command == "replay":  # the shipped humanoid sample
        return ["replay", *extra, "--out", str(out), "--no-video"]
    if command == "eval":
        return ["eval", str(run), "--no-progress", *extra]
    if command == "rooms":
        return ["rooms", "--out", str(out), "--no-progress", *extra]
    if command == "data-generate":
        return ["data", "generate", "pointmaze", "--out", str(out), "--no-progress", *extra]
    if command == "sweep":
        return ["sweep", "nospec.toml", *extra]
    raise AssertionError(command)


@pytest.mark.parametrize("command, extra, expect", OPTION_CASES,
                         ids=[f"{c}{''.join(e)}" for c, e, _ in OPTION_CASES])
def test_bad_option(capsys, tmp_path, small, command, extra, expect):
    """Each bad option value: refused at parse time (or by the library check it names) before anything is written."""
    out = tmp_path / "out"
    refused(capsys, option_argv(command, extra, small, out), expect, small["runs"], small["agents"], small["data"])
    assert not out.exists() or command in ("umap",), f"{out} was written for a refused option"


# ---------------------------------------------------------------- outputs

def _unwritable(kind: str, tmp_path: Path) -> str:
    if kind == "file":
        f = tmp_path / "a-file"
        f.write_text("x")
        return str(f)
    if kind == "dev_null":
        return "/dev/null"
    if kind == "proc":
        return "/proc/x"
    if kind == "under_a_file":
        f = tmp_path / "a-file"
        f.write_text("x")
        return str(f / "runs")
    raise AssertionError(kind)


OUT_COMMANDS = {
    "train-ablations": lambda s, o: ["train-ablations", "--dataset", str(s["data"]), "--out", o, *TRAIN_A],
    "train": lambda s, o: ["train", "--dataset", str(s["data"]), "--out", o, *TRAIN],
    "umap": lambda s, o: ["umap", "--dataset", str(s["data"]), "--out", str(s["runs"]), "--dest", o, "--no-progress"],
    "neighbours": lambda s, o: ["neighbours", "--reference", "index:0", "--out", o, "--no-video", "--no-progress"],
    "replay": lambda s, o: ["replay", "index:0", "--out", o, "--no-video"],
    "rooms": lambda s, o: ["rooms", "--out", o, "--steps", "1", "--no-progress"],
    "data-generate": lambda s, o: ["data", "generate", "pointmaze", "--out", o, "--episodes", "1", "--no-progress"],
    "report": lambda s, o: ["report", str(s["runs"]), "--dest", o],
    "eval": lambda s, o: ["eval", o, "--episodes", "1"],
}


@pytest.mark.parametrize("command", sorted(OUT_COMMANDS))
@pytest.mark.parametrize("kind", ("file", "dev_null", "proc", "under_a_file"))
def test_unwritable_output(capsys, tmp_path, small, command, kind):
    """--out/--dest (eval: its run directory) that cannot be a writable directory: refused before any work."""
    target = _unwritable(kind, tmp_path)
    refused(capsys, OUT_COMMANDS[command](small, target), "directory", tmp_path, small["runs"])


def test_read_only_directory(capsys, tmp_path, small):
    """A read-only place (root ignores mode bits: a read-only mount is simulated by EROFS from mkstemp)."""
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    import tempfile
    real = tempfile.mkstemp

    def mkstemp(*a, dir=None, **k):
        if dir is not None and Path(dir).resolve().is_relative_to(ro.resolve()):
            raise OSError(errno.EROFS, "Read-only file system")
        return real(*a, dir=dir, **k)

    try:
        with pytest.MonkeyPatch.context() as mp:
            mp.setattr(tempfile, "mkstemp", mkstemp)
            refused(capsys, OUT_COMMANDS["train-ablations"](small, str(ro / "runs")), "not writable: Read-only",
                    tmp_path)
    finally:
        ro.chmod(0o755)


def test_full_disk_keeps_checkpoint_and_config(tmp_path, small):
    """The kernel refuses the checkpoint's bytes while the resumed run writes it (a child under RLIMIT_FSIZE below
    the checkpoint's size, as a full disk would refuse them): one line, exit 2; checkpoint, config and metrics as
    they were, no temp file left."""
    import resource
    import shutil

    out = tmp_path / "runs"
    shutil.copytree(small["runs"], out)
    run = out / small["name"] / "carl" / "seed0"
    before = snapshot(run)
    limit = (run / "checkpoint.pt").stat().st_size // 2  # above config.json and metrics.jsonl, below the checkpoint

    def limited():
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # the write fails with EFBIG instead of killing the child
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    proc = subprocess.run(_cli("train-ablations", "--dataset", str(small["data"]), "--out", str(out), *TRAIN_A[:2],
                               "--steps", "4", *TRAIN_A[4:]), capture_output=True, text=True, timeout=300,
                          preexec_fn=limited)
    err = [line for line in proc.stderr.splitlines() if line.strip()]
    assert proc.returncode == 2, (proc.returncode, err)
    assert len(err) == 1 and "File too large" in err[0] and "kept as it was" in err[0], err
    assert snapshot(run) == before
    assert json.loads((run / "config.json").read_text())["steps"] == 2
    assert not [p for p in run.iterdir() if p.name.startswith(".") and p.name != ".lock"]  # no temp file


# ---------------------------------------------------------------- interruption and concurrency

def _cli(*args: str) -> list[str]:
    """A child ``probe`` process with the FAST settings."""
    return [sys.executable, "-c", _FAST_MAIN % (FAST,), *args]




def _env():
    return dict(os.environ, OMP_NUM_THREADS="1", PYTHONPATH=str(ROOT))


def _wait_for(predicate, timeout: float = 60.0) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(0.02)
    return False


def _interrupt_after_checkpoint(argv: list[str], ckpt: Path, sig: int) -> subprocess.CompletedProcess:
    """Start ``argv``, send ``sig`` once ``ckpt`` exists (the run is mid-way), return the finished process."""
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=_env(), cwd=ROOT)
    _wait_for(lambda: ckpt.exists() or proc.poll() is not None, 120)
    if proc.poll() is None:
        proc.send_signal(sig)
    out, err = proc.communicate(timeout=120)
    return subprocess.CompletedProcess(argv, proc.returncode, out, err)


@pytest.mark.slow
@pytest.mark.parametrize("sig", (signal.SIGKILL, signal.SIGINT), ids=("SIGKILL", "SIGINT"))
def test_interrupted_train_ablations_resumes_bit_identically(tmp_path, small, sig):
    """Interrupted after its first checkpoint (step 20), then the same command again: equal to an uninterrupted run."""
    from probe.training.runs import load_checkpoint

    argv = ["train-ablations", "--dataset", str(small["data"]), "--methods", "single-action-idm", "--steps", "300",
            "--batch-size", "8", "--k", "5", "--jobs", "1", "--no-progress"]
    part, full = tmp_path / "part", tmp_path / "full"
    ckpt = part / small["name"] / "single-action-idm" / "seed0" / "checkpoint.pt"
    res = _interrupt_after_checkpoint(_cli(*argv, "--out", str(part)), ckpt, sig)
    if sig == signal.SIGINT and res.returncode == 130:
        lines = [line for line in res.stderr.splitlines() if line.strip()]
        assert lines == ["probe: interrupted; rerun the same command to resume"], res.stderr
    if sig == signal.SIGINT:  # an interrupt cleans up; a SIGKILL mid-write may leave a temp file ...
        assert not list(part.rglob("*.tmp"))
    assert main([*argv, "--out", str(part)]) == 0
    assert not list(part.rglob("*.tmp"))  # ... which the next start removes
    assert main([*argv, "--out", str(full)]) == 0
    a, b = load_checkpoint(ckpt), load_checkpoint(full / ckpt.relative_to(part))
    assert a["step"] == b["step"] == 300 and a["rng"] == b["rng"]
    assert all(torch.equal(a["model"][k], b["model"][k]) for k in a["model"])


@pytest.mark.slow
def test_interrupted_probe_train_resumes_bit_identically(tmp_path, small):
    """SIGINT after probe train's first checkpoint, then the same command: equal to an uninterrupted run."""
    from probe.training.runs import load_checkpoint

    argv = ["train", "--dataset", str(small["data"]), "--agent", "hgcbc", "--steps", "200", "--batch-size", "8",
            "--no-progress"]
    part, full = tmp_path / "part", tmp_path / "full"
    ckpt = part / small["name"] / "hgcbc" / "seed0" / "checkpoint.pt"
    res = _interrupt_after_checkpoint(_cli(*argv, "--out", str(part)), ckpt, signal.SIGINT)
    assert res.returncode in (0, 130), res.stderr
    assert not list(part.rglob("*.tmp"))
    assert main([*argv, "--out", str(part)]) == 0
    assert main([*argv, "--out", str(full)]) == 0
    a, b = load_checkpoint(ckpt), load_checkpoint(full / ckpt.relative_to(part))
    assert a["step"] == b["step"] == 200
    assert all(torch.equal(a["model"][k], b["model"][k]) for k in a["model"])


@pytest.mark.slow
def test_killed_data_generate_resumes_to_the_same_files(tmp_path):
    """SIGKILL during probe data generate, then the same command: the files equal an uninterrupted generation."""
    argv = ["data", "generate", "pointmaze", "--episodes", "4", "--episode-steps", "100", "--seed", "3",
            "--no-progress"]
    part, full = tmp_path / "part", tmp_path / "full"
    proc = subprocess.Popen(_cli(*argv, "--out", str(part)), env=_env(), cwd=ROOT, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=True)
    _wait_for(lambda: part.exists() and any(part.rglob("*")) or proc.poll() is not None, 60)
    time.sleep(0.3)
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    assert main([*argv, "--out", str(part)]) == 0
    assert main([*argv, "--out", str(full)]) == 0
    for name in ("pointmaze-medium-navigate-v0.npz", "pointmaze-medium-navigate-v0-val.npz"):
        a, b = np.load(part / name), np.load(full / name)
        assert all(np.array_equal(a[k], b[k]) for k in b.files)


def test_second_process_on_a_locked_run_directory_exits_2_naming_the_holder(capsys, tmp_path, small):
    """The lock is fcntl.flock on <run>/.lock: a second holder (another process) is refused, nothing written."""
    import fcntl
    import shutil

    out = tmp_path / "runs"
    shutil.copytree(small["runs"], out)
    run = out / small["name"] / "carl" / "seed0"
    fd = os.open(run / ".lock", os.O_RDWR | os.O_CREAT)
    os.write(fd, b"pid 4242 on elsewhere\n")
    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    try:
        msg = refused(capsys, ["train-ablations", "--dataset", str(small["data"]), "--out", str(out), *TRAIN_A[:2],
                               "--steps", "4", *TRAIN_A[4:]], "is in use by pid 4242 on elsewhere", run)
        assert str(run) in msg
    finally:
        os.close(fd)
    assert main(["train-ablations", "--dataset", str(small["data"]), "--out", str(out), *TRAIN_A[:2], "--steps", "4",
                 *TRAIN_A[4:]]) == 0


@pytest.mark.slow
def test_two_identical_train_ablations_at_once_never_interleave(capsys, tmp_path, small):
    """A second identical command while the first one trains: exit 2 naming the first's pid; the first goes on."""
    argv = ["train-ablations", "--dataset", str(small["data"]), "--methods", "single-action-idm", "--steps", "100000",
            "--batch-size", "8", "--k", "5", "--jobs", "1", "--no-progress", "--out", str(tmp_path / "o")]
    first = subprocess.Popen(_cli(*argv), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=_env(), cwd=ROOT)
    run = tmp_path / "o" / small["name"] / "single-action-idm" / "seed0"
    try:
        assert _wait_for(lambda: (run / "checkpoint.pt").exists(), 90)
        refused(capsys, argv, f"is in use by pid {first.pid}")  # the first one is writing: nothing to compare
        assert first.poll() is None  # still training, alone
    finally:
        first.kill()
        first.wait()


def test_duplicate_methods_train_one_directory_once(capsys, tmp_path, small):
    """--methods carl,carl --jobs 2 trains carl/seed0 once, not twice at once."""
    assert main(["train-ablations", "--dataset", str(small["data"]), "--out", str(tmp_path), "--methods", "carl,carl",
                 "--steps", "2", "--batch-size", "8", "--k", "5", "--jobs", "2", "--no-progress"]) == 0
    assert capsys.readouterr().out.count("carl/seed0/{config.json") == 1


@pytest.mark.slow
def test_jobs_workers_die_with_their_parent(tmp_path, monkeypatch):
    """--jobs N spawn workers run probe.training.runs.die_with_parent in their initializer: SIGKILL to the
    parent kills them too (checked on a child that calls it, then on its parent's death)."""
    from probe.training import launch as method_runs

    called = []
    monkeypatch.setattr("probe.training.runs.die_with_parent", lambda: called.append(True))
    method_runs._worker_init(1)
    assert called == [True]
    pid_file = tmp_path / "child.pid"
    code = ("import os, sys, time\n"
            "if os.fork() == 0:\n"
            "    from probe.training.runs import die_with_parent\n"
            "    die_with_parent()\n"
            f"    open({str(pid_file)!r}, 'w').write(str(os.getpid()))\n"
            "    time.sleep(60)\n"
            "    os._exit(0)\n"
            "time.sleep(60)\n")
    parent = subprocess.Popen([sys.executable, "-c", code], env=_env(), cwd=ROOT)
    assert _wait_for(lambda: pid_file.exists() and pid_file.read_text().strip(), 30)
    child = int(pid_file.read_text())
    parent.kill()
    parent.wait()

    def alive(pid):
        try:
            stat = Path(f"/proc/{pid}/stat").read_text()
        except FileNotFoundError:
            return False
        return stat.split(")")[-1].split()[0] != "Z"

    assert _wait_for(lambda: not alive(child), 10), f"worker {child} outlived its parent"


# ---------------------------------------------------------------- listeners

def _listening_addresses() -> list[str]:
    """Local addresses of every TCP socket in LISTEN state owned by this process."""
    inodes = set()
    for fd in Path("/proc/self/fd").iterdir():
        try:
            target = os.readlink(fd)
        except OSError:
            continue
        if target.startswith("socket:["):
            inodes.add(target[8:-1])
    out = []
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        for line in Path(table).read_text().splitlines()[1:]:
            cols = line.split()
            if cols[3] == "0A" and cols[9] in inodes:  # 0A: LISTEN
                out.append(cols[1].split(":")[0])
    return out


def test_no_server_listens_beyond_loopback():
    """viser (the only server the workbench starts; rerun only writes .rrd files) binds 127.0.0.1 only."""
    import contextlib
    import inspect

    import viser

    from viz import viser_scene

    assert inspect.signature(viser_scene.serve_scene).parameters["host"].default == "127.0.0.1"
    with contextlib.redirect_stdout(io.StringIO()):
        server = viser.ViserServer(host=inspect.signature(viser_scene.serve_scene).parameters["host"].default, port=0,
                                   verbose=False)
    try:
        time.sleep(0.3)
        addresses = _listening_addresses()
        assert addresses, "the viser server is not listening"
        loopback = {socket.inet_aton("127.0.0.1")[::-1].hex().upper(), "0000000000000000FFFF00000100007F",
                    "00000000000000000000000001000000"}
        assert set(addresses) <= loopback, addresses
    finally:
        with contextlib.redirect_stdout(io.StringIO()):
            server.stop()
    sources = "".join(p.read_text() for p in list((ROOT / "viz").glob("*.py")) + list((ROOT / "probe").rglob("*.py")))
    for call in ("rr.serve", "rr.spawn", "rr.connect", "serve_web", "0.0.0.0"):
        assert call not in sources, call
