"""Sweep specs: a small TOML file that names a grid of trials (``probe sweep``).

A spec (``studies/<name>/spec.toml``)::

    name = "s1-hgcbc-carl"          # the study; its trials live in <out>/<dataset>/<arm>/seed<S>
    kind = "agent"                  # "agent" (probe train + eval) or "method" (train-ablations)
    env = "pointmaze"               # and/or dataset = "/path/to/file.npz" (env names its family)
    seeds = "0-7"                   # "0-7", "0,3,5" or a list of integers
    steps = 5000                    # training budget of every trial
    batch_size = 256
    eval_every = 2500               # evaluate at 2500, 5000 (eval_step<N>.json); 0: only at the budget
    eval_episodes = 20              # per evaluation task (agents only)
    eval_tasks = [1, 2]             # optional: a subset of the env's evaluation tasks (default: all)
    out = "runs/studies"            # runs directory (relative to the current directory)
    results = "studies/s1/trials"   # optional: where each finished trial's small files are copied
    compare = ["hgcbc+carl", "hgcbc"]   # the paired difference the report leads with (A − B)
    agents = ["hgcbc", "hgcbc+carl"]    # the grid's arms, or [[arms]] tables below
    [overrides]                     # config overrides for every arm
    [[arms]]                        # an arm: a name, its agent or method, its own overrides
    name = "hiql-rep100"
    agent = "hiql"
    overrides = { rep_dim = 100 }
    [paper]                         # the paper's numbers for the report: mean and 95 % CI half-width (%)
    hgcbc = [0.0, 0.0]
    seeds = 8                       # optional: the seeds of the paper's table (the report names them)

Every value is checked here, before any trial runs, with a one-line error naming the key: sizes, counts,
seeds and rates (the top keys and every config override) against the one table of caps,
:data:`probe.config.limits.LIMITS`, that the CLI's options use.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import re
import stat
from pathlib import Path

import tomllib

from probe.config import defaults as config
from probe.config import limits
from probe.core import io as pio
from probe.core.errors import ProbeError

KINDS = ("agent", "method")
# Matched whole (fullmatch): a "$"-anchored match would let a name end in a newline.
ARM_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9+_.-]{0,63}")
TOP_KEYS = {"name", "kind", "env", "dataset", "seeds", "steps", "batch_size", "eval_every", "eval_episodes",
            "eval_seed", "eval_tasks", "preset", "out", "results", "compare", "agents", "methods", "arms", "overrides",
            "paper", "hypothesis", "primary_metric", "decision_rule", "budget_rule", "description"}
# Config keys an override may not change: they are the trial's identity, set by the sweep itself.
FIXED_KEYS = {"agent", "method", "seed", "steps", "batch_size", "dataset", "dataset_path", "dataset_sha256",
              "dataset_source", "env_name", "obs_dim", "action_dim", "base", "aux"}


@dataclasses.dataclass(frozen=True)
class Arm:
    """One column of the grid: a name (its run directory), the agent or method, its overrides."""

    name: str
    target: str
    overrides: dict


@dataclasses.dataclass(frozen=True)
class Trial:
    """One (arm, seed) of a sweep, with everything a worker needs to run it."""

    arm: Arm
    seed: int
    spec: "SweepSpec"

    @property
    def label(self) -> str:
        """``<arm>/seed<S>``."""
        return f"{self.arm.name}/seed{self.seed}"


@dataclasses.dataclass(frozen=True)
class SweepSpec:
    """A parsed, checked sweep spec (see the module docstring for the file format)."""

    name: str
    kind: str
    env: str | None
    dataset: str | None
    seeds: tuple[int, ...]
    steps: int
    batch_size: int
    eval_every: int
    eval_episodes: int
    eval_seed: int
    eval_tasks: tuple[int, ...] | None
    preset: str
    out: Path
    results: Path | None
    arms: tuple[Arm, ...]
    overrides: dict
    compare: tuple[str, str] | None
    paper: dict
    text: str  # the file as written (its sha256 identifies the spec)
    paper_seeds: int | None = None  # the seeds of the paper's table, when the spec gives them

    @property
    def sha256(self) -> str:
        """sha256 of the spec file's text."""
        return hashlib.sha256(self.text.encode()).hexdigest()

    def eval_steps(self) -> list[int]:
        """Steps at which every trial is evaluated: multiples of ``eval_every`` and the budget."""
        if self.eval_every <= 0:
            return [self.steps]
        return sorted(set(range(self.eval_every, self.steps + 1, self.eval_every)) | {self.steps})

    def trials(self) -> list[Trial]:
        """Every (arm, seed), seeds outermost so that a partial sweep holds paired seeds."""
        return [Trial(arm, seed, self) for seed in self.seeds for arm in self.arms]


def parse_seeds(value) -> tuple[int, ...]:
    """``"0-7"``, ``"0,2,5"``, an integer or a list of integers -> a tuple of distinct seeds ≥ 0."""
    if isinstance(value, bool):
        raise ProbeError(f"seeds must be integers, got {value!r}")
    if isinstance(value, int):
        seeds = [value]
    elif isinstance(value, list) and all(isinstance(s, int) and not isinstance(s, bool) for s in value):
        seeds = list(value)
    elif isinstance(value, str):
        seeds = []
        for part in (p.strip() for p in value.split(",") if p.strip()):
            m = re.fullmatch(r"(\d{1,9})(?:-(\d{1,9}))?", part)
            if not m:
                raise ProbeError(f"seeds: cannot read {part!r} (use e.g. '0-7' or '0,3,5')")
            seeds.extend(limits.seed_span(int(m.group(1)), int(m.group(2) or m.group(1))))
            limits.in_range("seeds", len(seeds), "seeds: the number of seeds")
    else:
        raise ProbeError(f"seeds must be a range such as '0-7' or a list of integers, got {value!r}")
    if not seeds:
        raise ProbeError("seeds: the list is empty")
    limits.in_range("seeds", len(seeds), "seeds: the number of seeds")
    for s in seeds:
        limits.in_range("seed", s, "seeds")
    seen: set[int] = set()
    for s in seeds:
        if s in seen:  # the CLI's --seeds (probe.cli.option_types.seed_list) refuses it in the same words
            raise ProbeError(f"seeds: seed {s} is listed twice")
        seen.add(s)
    return tuple(seeds)


def _positive_int(raw: dict, key: str, default: int | None, minimum: int = 1, quantity: str = "count") -> int:
    value = raw.get(key, default)
    if value is None:
        raise ProbeError(f"the spec has no {key!r}")
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise ProbeError(f"{key} must be an integer ≥ {minimum}, got {value!r}")
    return limits.in_range(quantity, value, key) if value >= 1 else value


def _schedule(steps: int, eval_every: int) -> None:
    """Refuse an evaluation schedule longer than LIMITS["evaluations"] before it is listed."""
    if eval_every > 0:
        limits.in_range("evaluations", -(-steps // eval_every),
                        f"the evaluation schedule (steps {steps} / eval_every {eval_every})")


def _tasks(value) -> tuple[int, ...] | None:
    if value is None:
        return None
    if not (isinstance(value, list) and value):
        raise ProbeError(f"eval_tasks must be a non-empty list of task ids, got {value!r}")
    return tuple(limits.in_range("task", t, "eval_tasks: a task id") for t in value)


def _overrides(value, where: str) -> dict:
    if value is None:
        return {}
    if not isinstance(value, dict):
        raise ProbeError(f"{where} must be a table of config keys")
    fixed = sorted(set(value) & FIXED_KEYS)
    if fixed:
        raise ProbeError(f"{where} may not set {fixed[0]!r}: the sweep sets it (use the spec's own key)")
    checked = {k: limits.check_config_value(k, v, f"{where}: {k}") for k, v in value.items()}
    return {k: tuple(v) if isinstance(v, list) else v for k, v in checked.items()}


# What each kind of trial trains: the names its arms may use, and the spec key (plural) that lists them.
TARGETS = {"agent": (config.AGENTS, "agent"),
           "method": (("carl", "single-action-carl", "multi-action-idm", "single-action-idm"), "method")}


def _arms(raw: dict, kind: str) -> tuple[Arm, ...]:
    known, field = TARGETS[kind]
    entries = []
    targets = raw.get(f"{field}s", []) or []
    if not (isinstance(targets, list) and all(isinstance(t, str) for t in targets)):
        raise ProbeError(f"{field}s must be a list of {field} names, e.g. {field}s = [{known[0]!r}], "
                         f"got {_shown(targets)}")
    for target in targets:
        entries.append({"name": target, field: target})
    tables = raw.get("arms", []) or []
    if not isinstance(tables, list):
        raise ProbeError(f"arms must be [[arms]] tables (a name, its {field}, its overrides), got {_shown(tables)}")
    for table in tables:
        if not isinstance(table, dict):
            raise ProbeError("each [[arms]] entry must be a table")
        entries.append(table)
    if not entries:
        raise ProbeError(f"the spec names no arms: give {field}s = [...] or [[arms]] tables")
    arms = []
    for entry in entries:
        target = entry.get(field)
        if target not in known:
            raise ProbeError(f"unknown {field} {target!r}: choose from {', '.join(known)}")
        name = entry.get("name", target)
        if not isinstance(name, str) or not ARM_NAME.fullmatch(name) or ".." in name:
            raise ProbeError(f"arm name {name!r} must be letters, digits and + _ . - (it names a directory)")
        extra = set(entry) - {"name", field, "overrides"}
        if extra:
            raise ProbeError(f"arm {name!r}: unknown key {sorted(extra)[0]!r}")
        arms.append(Arm(name, target, _overrides(entry.get("overrides"), f"arm {name!r} overrides")))
    names = [a.name for a in arms]
    if len(set(names)) != len(names):
        raise ProbeError(f"two arms are named {next(n for n in names if names.count(n) > 1)!r}")
    return tuple(arms)


def _compare(compare, arms: tuple[Arm, ...], path: Path) -> tuple[str, str] | None:
    """The spec's ``compare`` pair, two of its arms' names (None when it gives none)."""
    if compare is None:
        return None
    if not (isinstance(compare, list) and len(compare) == 2 and all(c in [a.name for a in arms] for c in compare)):
        raise ProbeError(f"{path}: compare must name two arms of the spec, got {compare!r}")
    return tuple(compare)


def _chosen_arms(arms: tuple[Arm, ...], chosen, path: Path) -> tuple[Arm, ...]:
    """The arms ``--arms`` keeps, in the spec's order (all of them when ``chosen`` is None)."""
    if chosen is None:
        return arms
    names = [a.name for a in arms]
    if not chosen:
        raise ProbeError(f"{path}: --arms names no arm")
    unknown = [a for a in chosen if a not in names]
    if unknown:
        raise ProbeError(f"{path}: no arm named {unknown[0]!r} (arms: {', '.join(names)})")
    return tuple(a for a in arms if a.name in chosen)


def load_spec(path: str | Path, out: str | Path | None = None, arms: list[str] | tuple[str, ...] | None = None
              ) -> SweepSpec:
    """Read and check a sweep spec; ``out`` overrides the spec's runs directory, ``arms`` (names of
    the spec's arms) keeps only those, in the spec's order (a trial's key does not depend on the
    other arms, so the rest of the spec resumes later as if it had run in one go)."""
    path = Path(path)
    _check_spec_file(path)
    text = pio.read_text_bounded(path)  # a binary file is a one-line error, not a UnicodeDecodeError
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ProbeError(f"{path}: not a valid TOML file ({' '.join(str(exc).split())})") from None
    except RecursionError:  # tomllib parses nested arrays and inline tables recursively
        raise ProbeError(f"{path}: not a sweep spec (its arrays or tables nest too deeply to read)") from None
    unknown = sorted(set(raw) - TOP_KEYS)
    if unknown:
        raise ProbeError(f"{path}: unknown key {unknown[0]!r} (known: {', '.join(sorted(TOP_KEYS))})")
    name = raw.get("name", path.stem)
    if not isinstance(name, str) or not ARM_NAME.fullmatch(name):
        raise ProbeError(f"{path}: name {name!r} must be letters, digits and + _ . -")
    kind = raw.get("kind", "agent")
    if kind not in KINDS:
        raise ProbeError(f"{path}: kind must be one of {', '.join(KINDS)}, got {kind!r}")
    preset = raw.get("preset", "cpu")
    if preset not in config.PRESETS:
        raise ProbeError(f"{path}: preset must be one of {', '.join(config.PRESETS)}")
    all_arms = _arms(raw, kind)
    compare = _compare(raw.get("compare"), all_arms, path)
    paper, paper_seeds = _paper(raw.get("paper", {}), path)
    all_arms = _chosen_arms(all_arms, arms, path)
    steps = _positive_int(raw, "steps", None, quantity="steps")
    eval_every = _positive_int(raw, "eval_every", 0, minimum=0)
    _schedule(steps, eval_every)
    batch_size = _positive_int(raw, "batch_size", 256, minimum=2, quantity="batch_size")
    eval_seed = _positive_int(raw, "eval_seed", 0, minimum=0, quantity="seed")
    env = raw.get("env", None if "dataset" in raw else "pointmaze")
    if env is not None and not (isinstance(env, str) and env.strip()):
        raise ProbeError(f"{path}: env must be an env name such as 'pointmaze', got {_shown(env)}")
    dataset = _named(raw["dataset"], "dataset", "an .npz file") if "dataset" in raw else None
    results = Path(_named(raw["results"], "results")) if "results" in raw else None
    return SweepSpec(name=name, kind=kind, env=env, dataset=dataset, seeds=parse_seeds(raw.get("seeds", 0)),
                     steps=steps, batch_size=batch_size, eval_every=eval_every,
                     eval_episodes=_positive_int(raw, "eval_episodes", 20),
                     eval_seed=eval_seed, eval_tasks=_tasks(raw.get("eval_tasks")),
                     preset=preset,
                     out=Path(out if out is not None else _named(raw.get("out", "runs"), "out")),
                     results=results, arms=all_arms,
                     overrides=_overrides(raw.get("overrides"), "overrides"), compare=compare,
                     paper=paper, text=text, paper_seeds=paper_seeds)


def _check_spec_file(path: Path) -> None:
    """ProbeError unless ``path`` is there and is a file: a directory, FIFO, device or socket is named as such
    (stat only, nothing is opened, so a FIFO cannot block). A symlink is followed here and refused by the read."""
    if path.is_dir():
        raise ProbeError(f"sweep spec {path} is a directory; give the spec file in it "
                         f"(e.g. {path / 'spec.toml'})")
    try:
        mode = os.stat(path).st_mode
    except FileNotFoundError:
        raise ProbeError(f"sweep spec not found: {path}") from None
    except (OSError, ValueError) as exc:
        raise ProbeError(f"cannot read sweep spec {path}: {getattr(exc, 'strerror', None) or exc}") from None
    if not stat.S_ISREG(mode):
        kind = next((name for test, name in _NOT_FILES if test(mode)), "not a file")
        raise ProbeError(f"sweep spec {path} is {kind}, not a regular file; give the spec file")


_NOT_FILES = ((stat.S_ISFIFO, "a FIFO"), (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
              (stat.S_ISSOCK, "a socket"))


def _shown(value, most: int = 80) -> str:
    """``repr(value)`` cut to ``most`` characters, for an error line that quotes what a spec wrote."""
    text = repr(value)
    return text if len(text) <= most else text[:most - 3] + "..."


def _is_number(value) -> bool:
    """A finite int or float that is not a bool (TOML's numbers)."""
    return isinstance(value, (int, float)) and not isinstance(value, bool) and abs(value) < float("inf")


def _paper(value, path) -> tuple[dict, int | None]:
    """The ``[paper]`` table: ``{arm: (mean, ci_half_width)}`` and its optional ``seeds`` (the paper's count)."""
    if not isinstance(value, dict):
        raise ProbeError(f"{path}: [paper] must be a table of [mean, ci_half_width] entries in percent, "
                         f"got {_shown(value)}")
    table = dict(value)
    seeds = table.pop("seeds", None)
    for key, entry in table.items():
        if not (isinstance(entry, list) and len(entry) == 2 and all(_is_number(x) for x in entry)):
            raise ProbeError(f"{path}: [paper] {key} must be [mean, ci_half_width], two numbers in percent, "
                             f"got {_shown(entry)}")
    if seeds is not None and (isinstance(seeds, bool) or not isinstance(seeds, int) or seeds < 1):
        raise ProbeError(f"{path}: [paper] seeds must be the paper's seed count (an integer >= 1), got {seeds!r}")
    return {k: tuple(float(x) for x in v) for k, v in table.items()}, seeds


def _named(value, key: str, what: str = "a directory") -> str:
    """A spec's path value, which must be a non-empty string (an empty one would mean the current directory)."""
    if not isinstance(value, str):
        raise ProbeError(f"spec {key} must name {what} (a string), got {_shown(value)}")
    if not value.strip():
        here = "; '.' for this one" if what == "a directory" else ""
        raise ProbeError(f"spec {key} must name {what}, got {value!r} (an empty path would mean the current "
                         f"directory{here})")
    return value


def trial_key(trial: Trial, dataset_sha256: str) -> dict:
    """What defines a trial's result: a finished trial whose recorded key differs is run again."""
    spec = trial.spec
    return json.loads(json.dumps({"kind": spec.kind, "target": trial.arm.target, "seed": trial.seed,
                                  "overrides": dict(spec.overrides, **trial.arm.overrides), "steps": spec.steps,
                                  "batch_size": spec.batch_size, "preset": spec.preset,
                                  "eval_steps": spec.eval_steps(), "eval_episodes": spec.eval_episodes,
                                  "eval_seed": spec.eval_seed, "eval_tasks": spec.eval_tasks,
                                  "dataset_sha256": dataset_sha256}))
