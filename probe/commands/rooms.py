"""``probe rooms``: the five-rooms skill-reuse experiment (paper §5.1, Q1), or its 20-room variant."""

from __future__ import annotations

from pathlib import Path

from probe import config, datasets
from probe.commands._common import device, int_at_least, parse_list, positive_int, print_table, seed, writable_dir
from probe.errors import ProbeError
from probe import io as pio

NAME = "rooms"
HELP = "train HIQL and HIQL+CARL in the training rooms, evaluate zero-shot in every room; print rooms solved"


def configure(p) -> None:
    """Options of rooms."""
    p.add_argument("--rooms", type=int, default=5, choices=[5, 20],
                   help="5: train in room 0, test in rooms 1-4; 20: train in rooms 0-3, test in 4-19")
    p.add_argument("--agents", default="hiql,hiql+carl", help="comma-separated agents")
    p.add_argument("--steps", type=positive_int, default=None, help=f"gradient steps (default {config.ROOMS['steps']})")
    p.add_argument("--batch-size", type=int_at_least(2), default=None, help=f"batch size (default {config.ROOMS['batch_size']})")
    p.add_argument("--seed", type=seed, default=0, help="seed of data, weights and sampler")
    p.add_argument("--out", default="runs", metavar="DIR", type=writable_dir, help="runs directory")
    p.add_argument("--device", default="auto", type=device, metavar="{auto,cpu,cuda}",
                   help="torch device: auto is cuda when CUDA is present, else cpu")
    p.add_argument("--no-progress", action="store_true", help="hide progress bars")


def run(args) -> int:
    """Generate (once) the data, train each agent (resumable), evaluate every room, write rooms.json."""
    from probe import rooms
    from probe.runs import load_agent, run_dir
    from probe.train import train_agent

    agents = parse_list(args.agents, "agent")
    bad = [a for a in agents if a not in config.AGENTS]
    if bad:
        raise ProbeError(f"unknown agent {bad[0]!r}: choose from {', '.join(config.AGENTS)}")
    spec = rooms.WORLDS[args.rooms]
    world = rooms.Rooms(spec["rooms"], spec["per_row"])
    name = f"rooms{args.rooms}"
    root = Path(args.out) / name
    paths = {"train": root / "data" / f"train-seed{args.seed}.npz", "all": root / "data" / f"all-seed{args.seed}.npz"}
    for split, room_ids in (("train", list(spec["train_rooms"])), ("all", list(range(spec["rooms"])))):
        if not paths[split].exists():
            rooms.write_dataset(paths[split], rooms.generate(world, room_ids, config.ROOMS["episodes_per_room"],
                                                             config.ROOMS["episode_steps"], args.seed))
    train_data, all_data = datasets.load_dataset(paths["train"]), datasets.load_dataset(paths["all"])
    results, rows = {}, []
    for agent_name in agents:
        cfg = config.rooms_config(agent_name)
        for key, value in (("steps", args.steps), ("batch_size", args.batch_size)):
            if value is not None:
                cfg[key] = value
        aux = config.split_agent(agent_name)[1] is not None
        cfg.update(dataset=name, dataset_path=str(paths["train"]), dataset_source="generated",
                   dataset_sha256=pio.sha256_file(paths["train"]), env_name=None, seed=args.seed,
                   aux_dataset_sha256=pio.sha256_file(paths["all"]) if aux else None)
        directory = run_dir(Path(args.out), name, agent_name, args.seed)
        train_agent(agent_name, train_data, None, cfg, directory, progress=not args.no_progress,
                    device=args.device, aux_data=all_data if aux else None)
        agent, saved = load_agent(directory)
        per_room = rooms.evaluate_rooms(agent, world, list(range(spec["rooms"])))
        train_ids = set(spec["train_rooms"])
        held = [r for r in per_room if r["room"] not in train_ids]
        results[agent_name] = {"run_dir": str(directory), "step": saved["step"], "rooms": per_room}
        rows.append({"agent": agent_name, "step": saved["step"],
                     "train_solved": f"{sum(r['solved'] for r in per_room if r['room'] in train_ids)}/{len(train_ids)}",
                     "held_out_solved": f"{sum(r['solved'] for r in held)}/{len(held)}",
                     "held_out_success": sum(r["success"] for r in held) / len(held)})
    held_ids = [r for r in range(spec["rooms"]) if r not in set(spec["train_rooms"])]
    floors = rooms.floors(world, held_ids, args.seed)  # what trivial policies score on the held-out rooms
    rows += [{"agent": f"floor: {k}", "step": "-", "train_solved": "-", "held_out_solved": f"{v['solved']}/{v['rooms']}",
              "held_out_success": v["success"]} for k, v in floors.items()]
    out = {"world": name, "train_rooms": list(spec["train_rooms"]), "tasks": [list(map(list, t)) for t in rooms.TASKS],
           "max_steps": rooms.MAX_STEPS, "solved_at": rooms.SOLVED_AT, "seed": args.seed, "agents": results,
           "floors": floors}
    pio.write_json_atomic(root / f"rooms-seed{args.seed}.json", out)
    print("\nwrote:")
    print(f"  {paths['train']}, {paths['all']}")
    for agent_name in agents:
        print(f"  {results[agent_name]['run_dir']}/{{config.json, checkpoint.pt, metrics.jsonl}}")
    print(f"  {root / f'rooms-seed{args.seed}.json'}\n")
    print_table(rows, ["agent", "step", "train_solved", "held_out_solved", "held_out_success"])
    return 0
