"""A fixed small pipeline through the CLI, and the sha256 of what it writes: run it before and after a change that
must not move any number, then compare the two files.

    python bench/pipeline_fingerprint.py --work /tmp/fp-work --out bench/results/fingerprint-before.json
    rm -rf /tmp/fp-work   # then check out the change
    python bench/pipeline_fingerprint.py --work /tmp/fp-work --out /tmp/fingerprint-after.json
    python bench/pipeline_fingerprint.py --compare bench/results/fingerprint-before.json /tmp/fingerprint-after.json

Use the same ``--work`` folder for both runs: a run's config (in config.json and in its checkpoint) records the
dataset's path.

The pipeline: generate a small pointmaze dataset; train-ablations 200 steps; a vectorised 2-seed CARL run; umap;
train hiql+carl 100 steps; eval 5 episodes; humanoid CARL 100 steps and neighbours --no-video; report on a committed
study. Every command runs as ``<this interpreter> -m probe`` with one torch thread and one job (CPU training is
bit-identical only at one thread count). Checkpoints and the data file are hashed as bytes; metrics.jsonl (row by
row) and the JSON summaries after dropping the keys that hold wall-clock times or paths, which differ between any
two runs of the same code.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
POINTMAZE = "pointmaze-medium-navigate-v0"
HUMANOID = "humanoidmaze-medium-navigate-v0"
# keys that hold wall-clock times, paths of the work folder or the machine: dropped (by suffix, or as a word part)
TIMING_SUFFIXES = ("_s", "_seconds")
TIMING_WORDS = ("seconds", "wall", "time", "elapsed", "started", "finished", "date", "path", "dir", "dest", "written",
                "files", "host", "machine", "cpu", "python", "torch_version")
BYTES = ("checkpoint.pt",)
SUMMARIES = ("metrics.json", "neighbours.json", "report.json", "eval.json", "config.json")


def probe(work: Path, *args: str) -> None:
    """One CLI command, in ``work``, with one thread; raises on a non-zero exit."""
    env = dict(os.environ, OMP_NUM_THREADS="1", MKL_NUM_THREADS="1", PROBE_DATA=str(work / "data"),
               MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"))
    print("$ probe", " ".join(args), flush=True)
    subprocess.run([sys.executable, "-m", "probe", *args], cwd=work, env=env, check=True,
                   stdout=subprocess.DEVNULL)


def run_pipeline(work: Path) -> None:
    """The fixed pipeline of the module docstring, into ``work``."""
    work.mkdir(parents=True, exist_ok=True)
    data = work / "data" / f"{POINTMAZE}.npz"
    common = ["--no-progress"]
    probe(work, "data", "generate", "pointmaze", "--episodes", "20", "--out", str(work / "data"), "--force", *common)
    probe(work, "train-ablations", "--dataset", str(data), "--steps", "200", "--batch-size", "64", "--jobs", "1",
          "--out", "runs", *common)
    probe(work, "train-ablations", "--dataset", str(data), "--methods", "carl", "--seeds", "0-1", "--vectorize",
          "--steps", "200", "--batch-size", "64", "--jobs", "1", "--out", "runs-vec", *common)
    probe(work, "umap", "--dataset", str(data), "--out", "runs", "--per-direction", "50", "--dest", "umap", *common)
    probe(work, "train", "--agent", "hiql+carl", "--dataset", str(data), "--steps", "100", "--batch-size", "64",
          "--out", "runs-agent", *common)
    probe(work, "eval", f"runs-agent/{POINTMAZE}/hiql+carl/seed0", "--episodes", "5")
    probe(work, "train-ablations", "--env", "humanoidmaze", "--methods", "carl", "--steps", "100", "--batch-size",
          "64", "--jobs", "1", "--out", "runs-h", *common)
    probe(work, "neighbours", "--env", "humanoidmaze", "--reference", "backward-walk", "--out", "runs-h", "--methods",
          "carl,random", "--no-video", "--dest", "nb", *common)
    probe(work, "report", str(ROOT / "studies/s2ext-hiql100-carl/trials"), "--spec",
          str(ROOT / "studies/s2ext-hiql100-carl/spec.toml"), "--dest", "report")


def _stable(obj):
    """``obj`` without the keys of :data:`TIMING` (at any depth)."""
    if isinstance(obj, dict):
        return {k: _stable(v) for k, v in obj.items()
                if not (k.endswith(TIMING_SUFFIXES) or any(t in k.lower() for t in TIMING_WORDS))}
    if isinstance(obj, list):
        return [_stable(v) for v in obj]
    return obj


def fingerprint(work: Path) -> dict[str, str]:
    """{relative path: sha256} of every checkpoint, metrics.jsonl and (timing-stripped) JSON summary in ``work``
    (:data:`TIMING_SUFFIXES`, :data:`TIMING_WORDS`)."""
    out = {}
    for path in sorted(work.rglob("*")):
        if not path.is_file() or "data" == path.relative_to(work).parts[0]:
            continue
        rel = str(path.relative_to(work))
        if path.name in BYTES or path.suffix == ".npz" and "eval" in path.name:
            out[rel] = hashlib.sha256(path.read_bytes()).hexdigest()
        elif path.name == "metrics.jsonl":
            rows = [_stable(json.loads(line)) for line in path.read_text().splitlines() if line.strip()]
            out[rel] = hashlib.sha256(json.dumps(rows, sort_keys=True).encode()).hexdigest()
        elif path.name in SUMMARIES:
            text = json.dumps(_stable(json.loads(path.read_text())), sort_keys=True)
            out[rel] = hashlib.sha256(text.encode()).hexdigest()
    data = work / "data" / f"{POINTMAZE}.npz"
    out[f"data/{data.name}"] = hashlib.sha256(data.read_bytes()).hexdigest()
    return out


def compare(a: Path, b: Path) -> int:
    """Print the files whose hashes differ between two fingerprint files; 0 when every shared file matches."""
    fa, fb = json.loads(a.read_text())["files"], json.loads(b.read_text())["files"]
    differ = sorted(k for k in fa.keys() & fb.keys() if fa[k] != fb[k])
    only = sorted(fa.keys() ^ fb.keys())
    print(f"{len(fa.keys() & fb.keys())} files in both, {len(differ)} differ, {len(only)} in one only")
    for k in differ:
        print(f"  differs: {k}")
    for k in only:
        print(f"  in one only: {k}")
    return 1 if differ or only else 0


def main() -> int:
    """Run the pipeline and write its fingerprint, or compare two fingerprints."""
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--work", type=Path, help="an empty folder to run the pipeline in")
    p.add_argument("--out", type=Path, help="where to write the fingerprint JSON")
    p.add_argument("--compare", nargs=2, type=Path, metavar=("A", "B"))
    p.add_argument("--rehash", action="store_true", help="hash the files of an earlier run in --work, without running")
    args = p.parse_args()
    if args.compare:
        return compare(*args.compare)
    if not args.rehash:
        run_pipeline(args.work)
    commit = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "HEAD"], capture_output=True, text=True).stdout
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({"commit": commit.strip(), "files": fingerprint(args.work)}, indent=2) + "\n")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
