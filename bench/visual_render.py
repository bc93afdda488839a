"""What OGBench 1.2.2's 64x64 visual envs cost per step on this CPU, and whether their frames repeat byte for byte.

    MUJOCO_GL=egl .venv/bin/python bench/visual_render.py [--steps 300] [--warmup 20] [--workers 1,2]
        [--families humanoidmaze,antmaze,cube-single,scene,puzzle-3x3] [--det-steps 100] [--seed 0]

For each family it times, with random actions (a seeded numpy generator, uniform in the action box):

- ``physics``: the state twin (e.g. ``humanoidmaze-medium-v0``), one worker: ``env.step`` only;
- ``visual``: the visual env (e.g. ``visual-humanoidmaze-medium-v0``): ``env.step``, which renders the 64x64
  observation; with 1 and with 2 worker processes (multiprocessing spawn, each its own env, released together by
  a barrier after their warm-up steps).

The envs are made as ``ogbench.make_env_and_datasets(..., env_only=True)`` makes them: ``gymnasium.make`` of the
dataset name with its dataset type removed (``visual-humanoidmaze-medium-navigate-v0`` ->
``visual-humanoidmaze-medium-v0``), so nothing is downloaded. Each measurement runs in a fresh spawned process.
CPU time is ``time.process_time`` of the worker process (all its threads, Mesa's llvmpipe rasteriser threads
included); wall time is ``time.perf_counter``. ``render`` = visual - physics, per step. The two-worker ``fps`` is
the frames of both workers over the span from the barrier to the later worker's end.

Determinism: per family, a process resets with ``--seed`` and steps ``--det-steps`` seeded random actions, hashing
each frame (sha256 of the uint8 bytes) and the qpos; it does so twice in one env (reset with the same seed), once
in a fresh env in the same process, and renders the last state twice more. A second spawned process repeats the
first run. Only this machine is tested; cross-machine identity is not.

Prints markdown tables; writes nothing.
"""

from __future__ import annotations

import argparse
import hashlib
import importlib.metadata
import multiprocessing as mp
import os
import platform
import subprocess
import sys
import time

FAMILIES = {
    # family: (visual dataset name, state twin env name)
    "humanoidmaze": ("visual-humanoidmaze-medium-navigate-v0", "humanoidmaze-medium-v0"),
    "antmaze": ("visual-antmaze-medium-navigate-v0", "antmaze-medium-v0"),
    "cube-single": ("visual-cube-single-play-v0", "cube-single-v0"),
    "scene": ("visual-scene-play-v0", "scene-v0"),
    "puzzle-3x3": ("visual-puzzle-3x3-play-v0", "puzzle-3x3-v0"),
}
ISSUE_MS = {"humanoidmaze": "37", "antmaze": "40", "cube-single": "131", "scene": "-", "puzzle-3x3": "-"}


def env_name(dataset_name: str) -> str:
    """The env id OGBench's make_env_and_datasets(env_only=True) makes for a goal-conditioned dataset name."""
    splits = dataset_name.split("-")
    return "-".join(splits[:-2] + splits[-1:])


def make(name: str):
    import warnings

    warnings.filterwarnings("ignore")
    import gymnasium
    import ogbench  # noqa: F401  (registers the envs)

    return gymnasium.make(name)


def actions(env, seed: int):
    import numpy as np

    rng = np.random.default_rng(seed)
    low, high = env.action_space.low, env.action_space.high
    while True:
        yield rng.uniform(low, high).astype(env.action_space.dtype)


def gl_renderer() -> str:
    """GL_VENDOR / GL_RENDERER of the current context (after a render), or why it could not be read."""
    try:
        from OpenGL import GL

        return f"{GL.glGetString(GL.GL_VENDOR).decode()} / {GL.glGetString(GL.GL_RENDERER).decode()}"
    except Exception as e:  # noqa: BLE001  (a report, not control flow)
        return f"unreadable: {type(e).__name__}: {e}"


def timed(name: str, steps: int, warmup: int, seed: int, barrier, queue) -> None:
    """Worker: warm up, wait at the barrier, time ``steps`` env steps; put the result on ``queue``."""
    try:
        env = make(name)
        env.reset(seed=seed)
        act = actions(env, seed)
        for _ in range(warmup):
            _, _, term, trunc, _ = env.step(next(act))
            if term or trunc:
                env.reset()
        renderer = gl_renderer() if name.startswith("visual-") else ""
        if barrier is not None:
            barrier.wait()
        t0_wall, t0_cpu = time.perf_counter(), time.process_time()
        start = time.time()
        for _ in range(steps):
            _, _, term, trunc, _ = env.step(next(act))
            if term or trunc:
                env.reset()
        cpu, wall = time.process_time() - t0_cpu, time.perf_counter() - t0_wall
        queue.put(dict(ok=True, cpu=cpu, wall=wall, start=start, end=start + wall, steps=steps, renderer=renderer))
    except Exception as e:  # noqa: BLE001
        queue.put(dict(ok=False, error=f"{type(e).__name__}: {e}"))


def measure(name: str, workers: int, steps: int, warmup: int, seed: int) -> dict:
    ctx = mp.get_context("spawn")
    queue = ctx.Queue()
    barrier = ctx.Barrier(workers)
    procs = [ctx.Process(target=timed, args=(name, steps, warmup, seed + i, barrier, queue)) for i in range(workers)]
    for p in procs:
        p.start()
    results = [queue.get() for _ in procs]
    for p in procs:
        p.join()
    bad = [r["error"] for r in results if not r["ok"]]
    if bad:
        return dict(ok=False, error=bad[0])
    span = max(r["end"] for r in results) - min(r["start"] for r in results)
    return dict(
        ok=True,
        cpu_ms=1000 * sum(r["cpu"] for r in results) / sum(r["steps"] for r in results),
        wall_ms=1000 * sum(r["wall"] for r in results) / sum(r["steps"] for r in results),
        fps=sum(r["steps"] for r in results) / span,
        renderer=results[0]["renderer"],
    )


def run_hashes(env, seed: int, steps: int, pin: bool = True) -> tuple[list[str], list[str]]:
    """Frame and qpos hashes of one seeded run. ``reset(seed=)`` alone does not fix OGBench 1.2.2's reset: it
    draws the task from the global ``np.random`` and (locomaze) takes its stabilising steps with the unseeded
    ``action_space.sample()``; ``pin`` seeds both and fixes task 1."""
    import numpy as np

    frames, qpos = [], []
    if pin:
        np.random.seed(seed)
        env.action_space.seed(seed)
        ob, _ = env.reset(seed=seed, options=dict(task_id=1))
    else:
        ob, _ = env.reset(seed=seed)
    frames.append(hashlib.sha256(ob.tobytes()).hexdigest())
    act = actions(env, seed)
    data = env.unwrapped.data if hasattr(env.unwrapped, "data") else env.unwrapped._data
    for _ in range(steps):
        ob, _, term, trunc, _ = env.step(next(act))
        frames.append(hashlib.sha256(ob.tobytes()).hexdigest())
        qpos.append(hashlib.sha256(data.qpos.tobytes()).hexdigest())
        if term or trunc:
            break
    return frames, qpos


def determinism(name: str, seed: int, steps: int, queue) -> None:
    try:
        env = make(name)
        loose = [run_hashes(env, seed, steps, pin=False)[0] for _ in range(2)]
        first = run_hashes(env, seed, steps)
        again = run_hashes(env, seed, steps)
        fresh = run_hashes(make(name), seed, steps)
        twice = [hashlib.sha256(env.unwrapped.render().tobytes()).hexdigest() for _ in range(2)]
        queue.put(dict(ok=True, loose=loose, first=first, again=again, fresh=fresh, twice=twice))
    except Exception as e:  # noqa: BLE001
        queue.put(dict(ok=False, error=f"{type(e).__name__}: {e}"))


def check_determinism(name: str, seed: int, steps: int) -> dict:
    ctx = mp.get_context("spawn")
    out = []
    for _ in range(2):  # one after the other: two separate processes
        queue = ctx.Queue()
        p = ctx.Process(target=determinism, args=(name, seed, steps, queue))
        p.start()
        out.append(queue.get())
        p.join()
    a, b = out
    if not (a["ok"] and b["ok"]):
        return dict(ok=False, error=a.get("error") or b.get("error"))

    def same(x, y) -> str:
        n = sum(p != q for p, q in zip(x, y)) + abs(len(x) - len(y))
        return "identical" if n == 0 else f"{n}/{max(len(x), len(y))} differ"

    return dict(
        ok=True,
        frames=len(a["first"][0]),
        reset_seed_only=same(*a["loose"]),
        reset_again=same(a["first"][0], a["again"][0]),
        fresh_env=same(a["first"][0], a["fresh"][0]),
        # `twice` renders the first env's state after its `again` run: both must equal that run's last frame
        render_twice=same(a["twice"], [a["again"][0][-1]] * 2),
        cross_process=same(a["first"][0], b["first"][0]),
        qpos_cross_process=same(a["first"][1], b["first"][1]),
    )


def load() -> str:
    return "/".join(f"{x:.2f}" for x in os.getloadavg())


def cpu_model() -> str:
    try:
        text = subprocess.run(["lscpu"], capture_output=True, text=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError):
        return platform.processor()
    info = dict(line.split(":", 1) for line in text.splitlines() if ":" in line)
    keys = ["Model name", "CPU family", "Model", "CPU(s)"]
    return ", ".join(f"{k} {info[k].strip()}" for k in keys if k in info)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=300)
    parser.add_argument("--warmup", type=int, default=20)
    parser.add_argument("--workers", default="1,2")
    parser.add_argument("--families", default=",".join(FAMILIES))
    parser.add_argument("--det-steps", type=int, default=100)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--skip-determinism", action="store_true")
    args = parser.parse_args()
    workers = [int(w) for w in args.workers.split(",")]
    families = args.families.split(",")

    import mujoco

    print(f"date {time.strftime('%Y-%m-%dT%H:%M:%SZ', time.gmtime())}; {cpu_model()}")
    env_vars = "; ".join(f"{k}={os.environ.get(k, '(unset)')}" for k in ("MUJOCO_GL", "LP_NUM_THREADS"))
    print(
        f"{env_vars}; ogbench {importlib.metadata.version('ogbench')}; mujoco {mujoco.__version__}"
        f"; python {platform.python_version()}; {args.steps} timed steps after {args.warmup} warm-up steps"
    )
    print()
    cols = ["family", "physics ms CPU / wall", "visual step ms CPU / wall", "render ms CPU / wall"]
    cols += [f"fps, {w} worker{'s' if w > 1 else ''}" for w in workers]
    cols += ["issue's ms (CPU)", "load 1/5/15 at start"]
    print("| " + " | ".join(cols) + " |")
    print("|" + "---|" * len(cols))
    renderers = {}
    for fam in families:
        visual_ds, state_name = FAMILIES[fam]
        row_load = load()
        phys = measure(state_name, 1, args.steps, args.warmup, args.seed)
        vis = {w: measure(env_name(visual_ds), w, args.steps, args.warmup, args.seed) for w in workers}
        if not phys["ok"] or not all(v["ok"] for v in vis.values()):
            err = phys.get("error") or next(v["error"] for v in vis.values() if not v["ok"])
            print(f"| {fam} | failed: {err} |")
            continue
        v1 = vis[workers[0]]
        renderers[fam] = v1["renderer"]
        cells = [
            f"{fam} (`{env_name(visual_ds)}` / `{state_name}`)",
            f"{phys['cpu_ms']:.2f} / {phys['wall_ms']:.2f}",
            f"{v1['cpu_ms']:.1f} / {v1['wall_ms']:.1f}",
            f"{v1['cpu_ms'] - phys['cpu_ms']:.1f} / {v1['wall_ms'] - phys['wall_ms']:.1f}",
        ]
        cells += [f"{vis[w]['fps']:.1f}" + (f" ({vis[w]['cpu_ms']:.0f} CPU ms/step)" if w > 1 else "") for w in workers]
        cells += [ISSUE_MS[fam], row_load]
        print("| " + " | ".join(cells) + " |", flush=True)
    print(f"\nload at end {load()}; GL: " + "; ".join(f"{k}: {v}" for k, v in renderers.items()))

    if args.skip_determinism:
        return
    print(
        f"\nDeterminism: seed {args.seed}, reset + {args.det_steps} seeded random actions, sha256 per frame;"
        " pinned = global np.random and action_space seeded too, task 1.\n"
    )
    cols = ["family", "frames", "`reset(seed=)` only, again", "pinned: same env, reset again"]
    cols += ["pinned: fresh env, same process", "render same state twice"]
    cols += ["second process (frames)", "second process (qpos)"]
    print("| " + " | ".join(cols) + " |")
    print("|" + "---|" * len(cols))
    for fam in families:
        d = check_determinism(env_name(FAMILIES[fam][0]), args.seed, args.det_steps)
        if not d["ok"]:
            print(f"| {fam} | failed: {d['error']} |")
            continue
        keys = ["frames", "reset_seed_only", "reset_again", "fresh_env", "render_twice", "cross_process"]
        keys += ["qpos_cross_process"]
        print("| " + " | ".join([fam] + [str(d[k]) for k in keys]) + " |", flush=True)
    print(f"\nload at end {load()}")


if __name__ == "__main__":
    sys.exit(main())
