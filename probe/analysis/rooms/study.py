"""``probe rooms`` as a library: seeds, agents (paper-faithful and φ-input), floors, probes, intervals.

:func:`run_rooms` is the entry point. Per seed it generates the seed's data (once), trains each
arm (resumable), and measures every room's success, the floors (:func:`probe.envs.rooms.floors`),
the invariance probe and the oracle-subgoal test (:mod:`probe.analysis.rooms.probes`); it writes
``rooms-seed<S>.json`` per seed, ``rooms-summary.json`` with, per arm, the mean and a
two-sided 95 % Student t interval over seeds and the paired difference of each
``+carl`` arm to its plain one (:mod:`probe.stats`), and ``rooms-summary.png``
(:func:`viz.rooms_plot.write_rooms_figure`: success against the floors, per room). Study R1's
reading of these numbers is the study's (``studies/r1-rooms/rule.py``, printed by
``studies/r1-rooms/read.py``).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Callable

import numpy as np

from probe.config import defaults as config
from probe.core import io as pio
from probe.core.errors import ProbeError
from probe.core.runtime import Runtime
from probe.data import datasets
from probe.envs import rooms
from probe.stats.intervals import t_interval
from probe.stats.paired import differences
from viz.rooms_plot import write_rooms_figure

ACTOR_INPUTS = ("state", "phi", "both")  # state: Algorithm 2 (paper-faithful); phi: both actors through φ
MEASURES = ("held_out_success", "held_out_solved", "train_success", "oracle_held_out_success",
            "invariance_cos", "invariance_chance")


def arm_name(agent: str, actor_inputs: str) -> str:
    """The run directory name of an arm: the agent, ``-phi`` appended for the variant."""
    # torch (~0.7 s) only on this path: the command imports this module and refuses bad options before torch loads
    from probe.analysis.rooms.local_agent import SUFFIX

    return agent + (SUFFIX if actor_inputs == "phi" else "")


def arms_for(agents: list[str], actor_inputs: str) -> list[tuple[str, str, str]]:
    """(arm, agent, inputs) for each agent and the chosen reading(s)."""
    if actor_inputs not in ACTOR_INPUTS:
        raise ProbeError(f"--actor-inputs must be one of {', '.join(ACTOR_INPUTS)}, got {actor_inputs!r}")
    bad = [a for a in agents if a not in config.AGENTS]
    if bad:
        raise ProbeError(f"unknown agent {bad[0]!r}: choose from {', '.join(config.AGENTS)}")
    readings = ["state", "phi"] if actor_inputs == "both" else [actor_inputs]
    if "phi" in readings:
        not_hiql = [a for a in agents if config.split_agent(a)[0] != "hiql"]
        if not_hiql:
            raise ProbeError(f"--actor-inputs phi needs HIQL agents, got {not_hiql[0]!r}")
    return [(arm_name(a, r), a, r) for r in readings for a in agents]


def seed_data(world: rooms.Rooms, spec: dict, root: Path, seed: int) -> dict[str, Path]:
    """The seed's training-room and all-room datasets (generated once) under ``root/data``."""
    paths = {"train": root / "data" / f"train-seed{seed}.npz", "all": root / "data" / f"all-seed{seed}.npz"}
    for split, room_ids in (("train", list(spec["train_rooms"])), ("all", list(range(spec["rooms"])))):
        if not paths[split].exists():
            rooms.write_dataset(paths[split], rooms.generate(world, room_ids, config.ROOMS["episodes_per_room"],
                                                             config.ROOMS["episode_steps"], seed))
    return paths


@dataclasses.dataclass(frozen=True)
class RoomsOptions:
    """The options of :func:`run_rooms` (``probe rooms``); checked when built, each problem a one-line ProbeError."""

    rooms: int = 5  #: the world: 5 (train in room 0, test in 1-4) or 20 (train in rooms 0-3, test in 4-19)
    agents: tuple[str, ...] | list[str] = ("hiql", "hiql+carl")  #: agents to train, each an arm per reading
    seeds: tuple[int, ...] | list[int] = (0,)  #: seeds of data, weights and sampler, run and aggregated
    steps: int | None = None  #: gradient steps (None: config.ROOMS's)
    batch_size: int | None = None  #: batch size (None: config.ROOMS's)
    out: str | Path = "runs"  #: runs directory (the world's data, runs and summaries go under <out>/rooms<N>)
    actor_inputs: str = "state"  #: state (the paper's Algorithm 2), phi (both actors through φ) or both

    def __post_init__(self) -> None:
        if self.rooms not in rooms.WORLDS:
            raise ProbeError(f"--rooms must be one of {', '.join(map(str, rooms.WORLDS))}, got {self.rooms}")
        arms_for(list(self.agents), self.actor_inputs)


def train_arm(arm: tuple[str, str, str], paths: dict[str, Path], seed: int, options: RoomsOptions,
              runtime: Runtime):
    """Train (or resume) one arm (``(arm, agent, actor inputs)`` of :func:`arms_for`) of one seed; returns (agent,
    saved config, run directory)."""
    # torch (~0.7 s) only on this path: the command imports this module and refuses bad options before torch loads
    from probe.analysis.rooms.local_agent import load_local_agent, train_local_agent
    from probe.training.loop import train
    from probe.training.runs import load_agent, run_dir

    arm_dir, agent_name, inputs = arm
    name, out = f"rooms{options.rooms}", Path(options.out)
    steps, batch_size = options.steps, options.batch_size
    cfg = config.rooms_config(agent_name)
    for key, value in (("steps", steps), ("batch_size", batch_size)):
        if value is not None:
            cfg[key] = value
    aux = config.split_agent(agent_name)[1] is not None
    cfg.update(dataset=name, dataset_path=str(paths["train"]), dataset_source="generated",
               dataset_sha256=pio.sha256_file(paths["train"]), env_name=None, seed=seed,
               aux_dataset_sha256=pio.sha256_file(paths["all"]) if aux else None)
    train_data = datasets.load_dataset(paths["train"])
    all_data = datasets.load_dataset(paths["all"]) if aux else None
    directory = run_dir(out, name, arm_dir, seed)
    if inputs == "phi":
        train_local_agent(agent_name, train_data, cfg, directory, runtime, aux_data=all_data)
        agent, saved = load_local_agent(directory)
    else:
        train([cfg], [directory], train_data, None, runtime, desc=agent_name, aux_data=all_data)
        agent, saved = load_agent(directory)
    return agent, saved, directory


def measure_arm(agent, saved: dict, inputs: str, world: rooms.Rooms, spec: dict) -> dict:
    """Per-room success, the oracle-subgoal test and the invariance probe of one trained arm."""
    # torch (~0.7 s) only on this path: the command imports this module and refuses bad options before torch loads
    from probe.analysis.rooms.probes import encoder_embed, invariance, oracle_subgoal_policy

    all_rooms = list(range(spec["rooms"]))
    train_ids = set(spec["train_rooms"])
    held = [r for r in all_rooms if r not in train_ids]
    per_room = rooms.evaluate_rooms(agent, world, all_rooms)
    oracle = rooms.evaluate_policy(oracle_subgoal_policy(agent, world, int(saved["subgoal_steps"]), inputs == "phi"),
                                   world, all_rooms)
    inv = invariance(encoder_embed(agent.goal_rep), world, all_rooms)
    held_rows = [r for r in per_room if r["room"] in held]
    return {"step": saved["step"], "actor_inputs": inputs, "rooms": per_room, "oracle_rooms": oracle,
            "invariance": inv,
            "held_out_success": float(np.mean([r["success"] for r in held_rows])),
            "held_out_solved": int(sum(r["solved"] for r in held_rows)),
            "train_success": float(np.mean([r["success"] for r in per_room if r["room"] in train_ids])),
            "oracle_held_out_success": float(np.mean([r["success"] for r in oracle if r["room"] in held])),
            "invariance_cos": inv["mean_cos"], "invariance_chance": inv["chance_cos"]}


def summarize_seeds(per_seed: dict[int, dict], arms: list[str], floor_names: list[str]) -> dict:
    """Per arm and measure: per-seed values, mean and 95 % t interval; per floor the same; the
    paired ``<agent>+carl − <agent>`` differences within each reading."""
    def stat(values: dict) -> dict:
        vals = list(values.values())
        ci = t_interval(vals)["ci"]
        return {"per_seed": {str(s): v for s, v in values.items()}, "mean": float(np.mean(vals)) if vals else None,
                "ci95": ci if ci[0] is not None else None, "n": len(vals)}

    out = {"arms": {}, "floors": {}, "paired": {}}
    for arm in arms:
        out["arms"][arm] = {m: stat({s: r["arms"][arm][m] for s, r in per_seed.items() if arm in r["arms"]})
                            for m in MEASURES}
    for f in floor_names:
        out["floors"][f] = stat({s: r["floors"][f]["success"] for s, r in per_seed.items()})
    for arm in arms:
        if "+carl" not in arm:
            continue
        base = arm.replace("+carl", "")
        if base not in arms:
            continue
        common = [s for s, r in per_seed.items() if arm in r["arms"] and base in r["arms"]]
        out["paired"][f"{arm} - {base}"] = {
            m: stat(differences({s: per_seed[s]["arms"][arm][m] for s in common},
                                {s: per_seed[s]["arms"][base][m] for s in common}, order=common.index))
            for m in MEASURES}
    return out


def run_rooms(options: RoomsOptions, runtime: Runtime | None = None, log: Callable[[str], None] | None = None) -> dict:
    """Every seed and arm of ``options``: train, measure, floors; write rooms-seed<S>.json and rooms-summary.json.
    ``runtime``: the device and progress bars (default: cpu, no bars).

    Returns ``{"summary", "rows", "paths"}``: rows one per arm and floor for printing.
    """
    runtime = runtime or Runtime(progress=False)
    log = log or (lambda _line: None)
    n_rooms, seeds, actor_inputs = options.rooms, list(options.seeds), options.actor_inputs
    arms = arms_for(list(options.agents), actor_inputs)
    spec = rooms.WORLDS[n_rooms]
    world = rooms.Rooms(spec["rooms"], spec["per_row"])
    name, root = f"rooms{n_rooms}", Path(options.out) / f"rooms{n_rooms}"
    held = [r for r in range(spec["rooms"]) if r not in set(spec["train_rooms"])]
    per_seed, paths_written = {}, []
    for seed in seeds:
        paths = seed_data(world, spec, root, seed)
        record = {"world": name, "seed": seed, "train_rooms": list(spec["train_rooms"]), "held_out_rooms": held,
                  "tasks": [list(map(list, t)) for t in rooms.TASKS], "max_steps": rooms.MAX_STEPS,
                  "solved_at": rooms.SOLVED_AT, "arms": {}, "agents": {},
                  "floors": rooms.floors(world, held, seed)}
        for arm, agent_name, inputs in arms:
            agent, saved, directory = train_arm((arm, agent_name, inputs), paths, seed, options, runtime)
            measured = measure_arm(agent, saved, inputs, world, spec)
            record["arms"][arm] = dict(measured, agent=agent_name, run_dir=str(directory))
            record["agents"][arm] = {"run_dir": str(directory), "step": saved["step"], "rooms": measured["rooms"]}
            log(f"seed {seed} {arm}: held-out success {measured['held_out_success']:.2f}, oracle subgoals "
                f"{measured['oracle_held_out_success']:.2f}, invariance cos {measured['invariance_cos']:.3f}")
        path = root / f"rooms-seed{seed}.json"
        pio.write_json_atomic(path, record)
        paths_written.append(path)
        per_seed[seed] = record
    floor_names = list(next(iter(per_seed.values()))["floors"])
    summary = summarize_seeds(per_seed, [a for a, _g, _i in arms], floor_names)
    summary.update(world=name, seeds=seeds, held_out_rooms=held,
                   rules={"interval": "two-sided 95 % Student t over seeds (scipy.stats.t, n - 1 df)",
                          "paired": "<agent>+carl minus <agent> per seed (same data and initial weights)",
                          "decision": "studies/r1-rooms/rule.py"})
    tag = "" if actor_inputs == "state" else f"-{actor_inputs}"
    summary_path = root / f"rooms-summary{tag}.json"
    pio.write_json_atomic(summary_path, summary)
    paths_written.append(summary_path)

    figure = write_rooms_figure(root / f"rooms-summary{tag}.png", summary, per_seed, list(spec["train_rooms"]),
                                title=f"{name}: held-out success over {len(seeds)} seed(s)")
    paths_written.append(Path(figure["path"]))
    return {"summary": summary, "rows": summary_rows(summary, len(held)), "paths": paths_written}


def _ci_text(entry: dict, digits: int = 2) -> str:
    if entry.get("mean") is None:
        return "-"
    ci = entry.get("ci95")
    text = f"{entry['mean']:.{digits}f}"
    return text + (f" [{ci[0]:.{digits}f}, {ci[1]:.{digits}f}]" if ci else "")


def summary_rows(summary: dict, n_held: int) -> list[dict]:
    """Rows for the printed table: each arm's measures (mean [95 % CI]), then each floor, then each paired
    difference."""
    rows = []
    for arm, m in summary["arms"].items():
        rows.append({"arm": arm, "seeds": m["held_out_success"]["n"], "train_success": _ci_text(m["train_success"]),
                     "held_out_success": _ci_text(m["held_out_success"]),
                     f"held_out_solved (of {n_held})": _ci_text(m["held_out_solved"], 1),
                     "oracle_subgoal_success": _ci_text(m["oracle_held_out_success"]),
                     "invariance_cos": _ci_text(m["invariance_cos"], 3),
                     "chance_cos": _ci_text(m["invariance_chance"], 3)})
    for f, v in summary["floors"].items():
        rows.append({"arm": f"floor: {f}", "seeds": v["n"], "held_out_success": _ci_text(v)})
    for pair, d in summary["paired"].items():
        rows.append({"arm": pair, "seeds": d["held_out_success"]["n"], "train_success": _ci_text(d["train_success"]),
                     "held_out_success": _ci_text(d["held_out_success"]),
                     f"held_out_solved (of {n_held})": _ci_text(d["held_out_solved"], 1),
                     "oracle_subgoal_success": _ci_text(d["oracle_held_out_success"]),
                     "invariance_cos": _ci_text(d["invariance_cos"], 3)})
    return rows
