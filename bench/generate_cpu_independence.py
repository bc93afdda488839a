"""Do the generated datasets' bytes depend on the CPU's dispatch? (issue 26, item 7: the humanoid generator)

Each setting runs in a fresh interpreter, whose OpenBLAS, numpy and glibc read their dispatch settings
at start: the plain machine, another OpenBLAS kernel (``OPENBLAS_CORETYPE``), numpy without its
X86_V3 loops (``NPY_DISABLE_CPU_FEATURES``) and glibc's libm without its FMA/AVX2 variants
(``GLIBC_TUNABLES``). In each, a tiny-planner humanoid generation runs twice: as the generator runs
it (episodes in baseline-libm worker processes) and in the calling process under its own libm (what
version 1 did). With ``--shipped-steps N`` the first N steps of the shipped sample's training episode 0
are remade with its recorded parameters and compared; with ``--pointmaze-full`` the full default
pointmaze dataset is generated and its sha256 printed (~4 min).

    .venv/bin/python bench/generate_cpu_independence.py [--shipped-steps 300] [--pointmaze-full]
        [--out bench/results/generate_cpu_independence.json]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

SETTINGS = {
    "plain": {},
    "openblas SkylakeX": {"OPENBLAS_CORETYPE": "SkylakeX"},
    "openblas Prescott": {"OPENBLAS_CORETYPE": "Prescott"},
    "numpy without X86_V3": {"NPY_DISABLE_CPU_FEATURES": "X86_V3"},
    "libm without FMA/AVX2": {"GLIBC_TUNABLES": "glibc.cpu.hwcaps=-AVX2,-FMA,-AVX"},
    "all three": {"OPENBLAS_CORETYPE": "SkylakeX", "NPY_DISABLE_CPU_FEATURES": "X86_V3",
                  "GLIBC_TUNABLES": "glibc.cpu.hwcaps=-AVX2,-FMA,-AVX"},
}
TINY = dict(seed=3, episodes=1, episode_steps=150, planner=dict(samples=16, iterations=1, horizon=12))
HUMANOID = "humanoidmaze-medium-navigate-v0"

TINY_RUN = """
import functools, hashlib, json, pathlib, sys
import threadpoolctl
from numpy._core._multiarray_umath import __cpu_features__
from probe.data.generate import episodes, humanoid
out = pathlib.Path(sys.argv[1])
shas = lambda paths: [hashlib.sha256(p.read_bytes()).hexdigest() for p in paths[:2]]
pooled = shas(humanoid.generate({name!r}, out / "pool", workers=1, progress=False, **{tiny!r}))
humanoid.run_pool = functools.partial(episodes.run_pool, baseline_libm=False)
here = shas(humanoid.generate({name!r}, out / "here", workers=1, progress=False, **{tiny!r}))
print(json.dumps(dict(pooled=pooled, in_process=here, x86_v3=bool(__cpu_features__.get("X86_V3")),
    openblas=[i["architecture"] for i in threadpoolctl.threadpool_info() if i["internal_api"] == "openblas"])))
"""

SHIPPED_RUN = """
import json, pathlib, sys, time
import numpy as np
from probe.data import datasets
from probe.data.generate import humanoid
sample = pathlib.Path(humanoid.__file__).parents[1] / "samples"
meta = json.loads((sample / "humanoidmaze-medium-navigate-v0.meta.json").read_text())
steps = int(sys.argv[2])
job = dict(meta["params"], work=sys.argv[1], episode_steps=steps)
t0 = time.time()
humanoid._run_tasks(job, [("train", 0)], lambda n: None)
ep = dict(np.load(pathlib.Path(sys.argv[1]) / "train_00000.npz", allow_pickle=False))
ship = datasets.read_members(sample / "humanoidmaze-medium-navigate-v0.npz")
out = {{"steps": steps, "wall_s": round(time.time() - t0, 1)}}
for k in ("observations", "actions", "qpos"):
    same = np.all(ep[k][:steps] == ship[k][:steps], axis=1)
    out[k] = {{"identical_rows": int(same.sum()), "first_differing": None if same.all() else int(np.argmin(same))}}
print(json.dumps(out))
"""


def _run(code: str, env: dict, *args: str) -> dict:
    full = {k: v for k, v in os.environ.items()
            if k not in ("OPENBLAS_CORETYPE", "NPY_DISABLE_CPU_FEATURES", "GLIBC_TUNABLES")}
    done = subprocess.run([sys.executable, "-c", code, *args], env=dict(full, **env), capture_output=True, text=True,
                          timeout=3600)
    if done.returncode:
        raise SystemExit(done.stderr[-3000:])
    return json.loads(done.stdout.strip().splitlines()[-1])


def main() -> None:
    """Run every setting, print a table and write the results as JSON."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--shipped-steps", type=int, default=300)
    ap.add_argument("--pointmaze-full", action="store_true")
    ap.add_argument("--out", default="bench/results/generate_cpu_independence.json")
    args = ap.parse_args()
    result = {"date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()), "tiny": TINY, "settings": {}}
    with tempfile.TemporaryDirectory() as tmp:
        for name, env in SETTINGS.items():
            t0 = time.time()
            row = _run(TINY_RUN.format(name=HUMANOID, tiny=TINY), env, str(Path(tmp) / name.replace(" ", "_")))
            row["wall_s"] = round(time.time() - t0, 1)
            result["settings"][name] = dict(row, env=env)
            print(f"{name:24s} pooled {row['pooled'][0][:12]}  in-process {row['in_process'][0][:12]}  "
                  f"openblas {row['openblas']}  x86_v3 {row['x86_v3']}", flush=True)
        pooled = {tuple(r["pooled"]) for r in result["settings"].values()}
        result["pooled_identical_in_every_setting"] = len(pooled) == 1
        if args.shipped_steps:
            result["shipped_sample"] = _run(SHIPPED_RUN.format(), {}, str(Path(tmp) / "shipped"),
                                            str(args.shipped_steps))
            print("shipped sample, episode 0:", json.dumps(result["shipped_sample"]), flush=True)
        if args.pointmaze_full:
            from probe.core import io as pio
            from probe.data.generate import run_generator

            t0 = time.time()
            paths = run_generator("pointmaze-medium-navigate-v0", Path(tmp) / "pointmaze", workers=1, progress=False)
            result["pointmaze_full"] = {"train_sha256": pio.sha256_file(paths[0]),
                                        "val_sha256": pio.sha256_file(paths[1]), "wall_s": round(time.time() - t0, 1)}
            print("pointmaze, full default:", json.dumps(result["pointmaze_full"]), flush=True)
    print("pooled bytes identical in every setting:", result["pooled_identical_in_every_setting"])
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2) + "\n")
    print("wrote", out)


if __name__ == "__main__":
    main()
