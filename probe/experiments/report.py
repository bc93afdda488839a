"""``probe report``: turn finished trials into tables with honest statistics.

Reads every trial under the given directories (``trial.json`` and ``eval_step<N>.json``,
as :mod:`probe.experiments.sweep` writes them; the small files alone are enough), and computes with
scipy.stats:

- per arm and evaluation step, the mean success over seeds with a two-sided 95 % Student
  t interval (``scipy.stats.t.interval``, n − 1 degrees of freedom);
- the paired difference A − B of two arms over their common seeds, with the paired t
  interval (``scipy.stats.ttest_rel(...).confidence_interval``) and a seed-level BCa
  bootstrap (``scipy.stats.bootstrap``, 10,000 resamples, fixed seed);
- the reading of the paired t interval in :mod:`probe.stats.verdicts`' words (against 0 and the
  paper's effect), which the S studies' rules (``studies/<id>/rule.py``) decide by;
- at the final step, over the (seeds, tasks) matrix of per-task success, rliable's aggregates
  (:mod:`probe.stats.aggregates`): each arm's IQM with its stratified-bootstrap interval, the probability of
  improvement of the compared pair (else of every pair) with its interval, and the performance profile
  (``profile.png``). They are reported beside the verdict and decide nothing.

The statistics are :mod:`probe.stats`' (intervals, the paired difference, the verdict words).

Numbers are in percent (success × 100) for agents, and losses for methods.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from probe.config.defaults import PAPER_BUDGET
from probe.config.limits import in_range
from probe.core import io as pio
from probe.core.errors import ProbeError
from probe.stats import aggregates, verdicts
from probe.stats.intervals import CONFIDENCE, t_interval
from probe.stats.paired import paired_difference
from probe.stats.power import design_power, power_sentence
from viz.profile_plot import performance_profile
from viz.report_plots import learning_curves


def find_trials(dirs: list[str | Path], skipped: list[dict] | None = None) -> list[dict]:
    """Every trial below ``dirs``: ``{"arm", "seed", "dir", "record", "evals": {step: eval json}}``.

    A trial is a directory holding ``trial.json`` or ``eval_step*.json``; its arm is the
    record's ``arm`` (else the parent directory's name) and its seed the ``seed<S>`` name.
    The same (arm, seed) found twice (a run directory and its committed copy) counts once.
    A trial whose files are malformed (:func:`read_trial`) is left out; ``skipped`` (if given)
    gets ``{"dir", "why"}`` for each.
    """
    found: dict[tuple[str, int], dict] = {}
    for root in map(Path, dirs):
        if not root.exists():
            raise ProbeError(f"no such directory: {root}")
        candidates = {p.parent for p in root.rglob("eval_step*.json")} | {p.parent for p in root.rglob("trial.json")}
        for d in sorted(candidates):
            if not (d.name.startswith("seed") and d.name[4:].isdigit()):
                continue
            try:
                trial = read_trial(d)
            except ProbeError as exc:
                if skipped is not None:
                    skipped.append({"dir": str(d), "why": str(exc)})
                continue
            if trial["evals"] and (trial["arm"], trial["seed"]) not in found:
                found[(trial["arm"], trial["seed"])] = trial
    return [found[k] for k in sorted(found)]


def read_trial(d: Path) -> dict:
    """One trial directory's record and evaluations; ProbeError naming the file and the field when one is not
    what :mod:`probe.experiments.sweep` writes (not an object, a seed or step that is not an integer in range,
    a success outside [0, 1], a loss or time that is not a finite number, nesting too deep to read)."""
    record = _read_json(d / "trial.json")
    record = {} if record is None else record
    where = d / "trial.json"
    arm = record.get("arm") or d.parent.name
    if not isinstance(arm, str):
        raise ProbeError(f"{where}: arm must be a name, got {_short(arm)}")
    seed = in_range("seed", record.get("seed", int(d.name[4:])), f"{where}: seed")
    for key in ("steps", "batch_size"):
        if record.get(key) is not None:
            in_range("steps", record[key], f"{where}: {key}")
    _number(record, "train_wall_s", where)
    if not isinstance(record.get("machine") or "", str):
        raise ProbeError(f"{where}: machine must be a name, got {_short(record['machine'])}")
    evals = {}
    for p in sorted(d.glob("eval_step*.json")):
        row = _read_json(p)
        if row is None:
            continue
        step = in_range("steps", row.get("step"), f"{p}: step")
        _number(row, "overall_success", p, high=1.0)
        for key in ("val_loss", "train_loss", "wall_s"):
            _number(row, key, p, low=None if key != "wall_s" else 0.0)
        tasks = row.get("tasks", [])
        if not isinstance(tasks, list) or not all(isinstance(t, dict) for t in tasks):
            raise ProbeError(f"{p}: tasks must be a list of objects, got {_short(tasks)}")
        for t in tasks:
            if isinstance(t.get("task_id"), bool) or not isinstance(t.get("task_id"), int) or t["task_id"] < 0:
                raise ProbeError(f"{p}: task_id must be an integer >= 0, got {_short(t.get('task_id'))}")
            _number(t, "success", p, high=1.0, required=True)
        evals[step] = row
    return {"arm": arm, "seed": seed, "dir": str(d), "record": record, "evals": evals}


def _number(row: dict, key: str, where: Path, low: float | None = 0.0, high: float | None = None,
            required: bool = False) -> None:
    """ProbeError unless ``row[key]`` is absent (and not ``required``), None, or a finite number in [low, high]."""
    value = row.get(key)
    if value is None and not required:
        return
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value) \
        and (low is None or value >= low) and (high is None or value <= high)
    if not ok:
        bounds = f" in [{low:g}, {high:g}]" if low is not None and high is not None else \
            (f" >= {low:g}" if low is not None else "")
        raise ProbeError(f"{where}: {key} must be a finite number{bounds}, got {_short(value)}")


def _short(value) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def machines(trials: list[dict]) -> dict[str, int]:
    """How many trials ran on each machine (trial.json's ``machine``; "not recorded" before it was)."""
    counts: dict[str, int] = {}
    for t in trials:
        name = t["record"].get("machine") or "not recorded"
        counts[name] = counts.get(name, 0) + 1
    return counts


def _read_json(path: Path) -> dict | None:
    """The JSON object in ``path``, None when there is no file; ProbeError when it is not a readable object."""
    if not path.exists():
        return None
    try:
        value = json.loads(pio.read_text_bounded(path))
    except json.JSONDecodeError as exc:
        raise ProbeError(f"{path} is not JSON ({exc.msg} at line {exc.lineno})") from None
    except RecursionError:
        raise ProbeError(f"{path} nests deeper than probe reads") from None
    if not isinstance(value, dict):
        raise ProbeError(f"{path} holds a JSON {type(value).__name__}, not an object")
    return value


def value_of(row: dict) -> float | None:
    """The primary number of one evaluation: success in percent, else the validation loss."""
    if row.get("overall_success") is not None:
        return 100.0 * float(row["overall_success"])
    return None if row.get("val_loss") is None else float(row["val_loss"])


def mean_ci(values) -> dict:
    """Mean, sd and the two-sided 95 % Student t interval of ``values`` (:func:`probe.stats.intervals.t_interval`)."""
    return t_interval(values, CONFIDENCE)


def _skipped_note(skipped: list[dict]) -> str:
    if not skipped:
        return ""
    return f"; {len(skipped)} left out as malformed, the first: {skipped[0]['why']}"


def build_report(trials: list[dict], compare: tuple[str, str] | None = None, paper: dict | None = None,
                 planned: dict | None = None, skipped: list[dict] | None = None,
                 paper_seeds: int | None = None) -> dict:
    """Statistics of ``trials`` (from :func:`find_trials`) as one JSON-ready dict; ``skipped``: the trials
    :func:`find_trials` left out, counted in the report; ``paper_seeds``: the seeds of the paper's table (None:
    the spec does not say, and the report does not claim a count).

    ``planned``: the study's pre-registered ``{"trials": n, "steps": budget}``; a report on
    fewer finished trials, or short of the budget, is marked interim and gives no verdict.
    """
    if not trials:
        raise ProbeError("no finished trials found (looked for trial.json / eval_step*.json in seed<S> directories)"
                         + _skipped_note(skipped or []))
    paper = paper or {}
    arms = sorted({t["arm"] for t in trials})
    steps = sorted({s for t in trials for s in t["evals"]})
    by_arm = {arm: [t for t in trials if t["arm"] == arm] for arm in arms}
    # The latest step that every arm has evaluated (the latest step of all when no step is shared).
    shared = [s for s in steps if all(any(s in t["evals"] for t in by_arm[a]) for a in arms)]
    final_step = max(shared or steps)

    def values(arm, step):
        return {t["seed"]: value_of(t["evals"][step]) for t in by_arm[arm]
                if step in t["evals"] and value_of(t["evals"][step]) is not None}

    summary = {arm: {str(step): mean_ci(values(arm, step).values()) for step in steps} for arm in arms}
    tasks = {}
    for arm in arms:
        per_task: dict[str, list[float]] = {}
        for t in by_arm[arm]:
            for row in t["evals"].get(final_step, {}).get("tasks", []):
                per_task.setdefault(f"task{row['task_id']}", []).append(100.0 * row["success"])
        tasks[arm] = {name: mean_ci(v) for name, v in sorted(per_task.items())}
    walls = [t["record"].get("train_wall_s") for t in trials if t["record"].get("train_wall_s") is not None]
    per_step = [t["record"]["train_wall_s"] / t["record"]["steps"] * 1024 / t["record"]["batch_size"] for t in trials
                if t["record"].get("train_wall_s") and t["record"].get("steps") and t["record"].get("batch_size")]
    eval_s = [row.get("wall_s") for t in trials for row in t["evals"].values() if row.get("wall_s") is not None]
    out = {"confidence": CONFIDENCE, "interval": "two-sided Student t over seeds", "arms": arms, "steps": steps,
           "final_step": final_step, "summary": summary, "tasks": tasks,
           "seeds": {arm: sorted(t["seed"] for t in by_arm[arm]) for arm in arms},
           "wall": {"trials": len(walls), "train_wall_s_mean": float(np.mean(walls)) if walls else None,
                    "train_wall_s_total": float(np.sum(walls)) if walls else None,
                    "eval_wall_s_mean": float(np.mean(eval_s)) if eval_s else None,
                    # the paper's budget, 1M steps x batch 1024, assuming a step's cost grows linearly
                    # with the batch (true of these matmul-bound CPU steps to within ~20 %, RESULTS.md)
                    "paper_budget_s_per_trial": float(np.mean(per_step)) * 1_000_000 if per_step else None,
                    "machines": machines(trials)},
           "paper": {k: list(v) for k, v in paper.items()}, "paper_seeds": paper_seeds,
           "arm_settings": arm_settings(by_arm),
           "skipped": list(skipped or []),
           "budget": budget(trials, final_step)}
    label = out["budget"]["label"]
    if compare:
        a, b = compare
        if a not in arms or b not in arms:
            raise ProbeError(f"cannot compare {a} and {b}: the trials hold arms {', '.join(arms)}")
        diff = paired_difference(values(a, final_step), values(b, final_step))
        effect = paper[a][0] - paper[b][0] if a in paper and b in paper else None
        finished = sum(1 for t in trials if t["record"].get("status") == "done")
        interim = planned is not None and (finished < planned["trials"] or final_step < planned["steps"])
        diff.update(a=a, b=b, step=final_step, paper_effect=effect, power=design_power(diff["differences"], effect),
                    verdict=(f"interim: {finished} of {planned['trials']} pre-registered trials finished; no verdict "
                             f"until all have (the interval so far: {verdicts.read(diff['t_ci'], effect, a, b)})")
                    if interim else verdicts.read(diff["t_ci"], effect, a, b, label),
                    curve={str(s): paired_difference(values(a, s), values(b, s)) for s in steps})
        out["difference"] = diff
    out["aggregates"] = task_aggregates(by_arm, final_step, compare)
    return out


PROFILE_TAUS = tuple(float(t) for t in range(101))  # the profile's success thresholds (%), one point apart


def score_matrices(by_arm: dict[str, list[dict]], step: int) -> dict[str, dict]:
    """Per arm, its per-task success (%) at ``step`` as ``{"tasks": [task ids], "seeds": [...], "scores": (seeds,
    tasks) array}``: the seeds whose evaluation at ``step`` holds every task that the arm's evaluations there name
    (a seed missing a task is left out, so that the matrix has no hole). An arm with no such seed is absent."""
    out = {}
    for arm, trials in by_arm.items():
        rows = {t["seed"]: {r["task_id"]: 100.0 * r["success"] for r in t["evals"].get(step, {}).get("tasks", [])}
                for t in trials}
        tasks = sorted({k for row in rows.values() for k in row})
        seeds = [s for s in sorted(rows) if tasks and all(k in rows[s] for k in tasks)]
        if seeds:
            out[arm] = {"tasks": tasks, "seeds": seeds,
                        "scores": np.array([[rows[s][k] for k in tasks] for s in seeds], dtype=float)}
    return out


def task_aggregates(by_arm: dict[str, list[dict]], step: int, compare: tuple[str, str] | None) -> dict | None:
    """rliable's aggregates (:func:`probe.stats.aggregates.aggregates`) of the arms' :func:`score_matrices` at
    ``step``: the IQM per arm, P(A > B) for the compared pair (else for every pair of arms in sorted order, A
    before B) when both arms hold the same tasks, and the performance profile at :data:`PROFILE_TAUS`. None when
    no arm's evaluations name tasks (a method study's losses)."""
    matrices = score_matrices(by_arm, step)
    if not matrices:
        return None
    names = sorted(matrices)
    pairs = [compare] if compare else [(a, b) for i, a in enumerate(names) for b in names[i + 1:]]
    pairs = [(a, b) for a, b in pairs
             if a in matrices and b in matrices and matrices[a]["tasks"] == matrices[b]["tasks"]]
    out = aggregates.aggregates({arm: m["scores"] for arm, m in matrices.items()}, pairs, PROFILE_TAUS)
    out.update(step=int(step), scores="success (%) per seed and task",
               tasks={arm: m["tasks"] for arm, m in matrices.items()},
               seeds={arm: m["seeds"] for arm, m in matrices.items()})
    return out


def arm_settings(by_arm: dict[str, list[dict]]) -> dict[str, dict]:
    """Per arm, the agent or method it trains and its config overrides (trial.json's ``key``), where every trial of
    the arm records the same ones; arms whose records hold no key, or disagree, are absent."""
    out = {}
    for arm, trials in by_arm.items():
        keys = [t["record"].get("key") for t in trials]
        if all(isinstance(k, dict) for k in keys):
            found = {json.dumps([k.get("target"), k.get("overrides") or {}], sort_keys=True) for k in keys}
            if len(found) == 1 and isinstance(keys[0].get("target"), str):
                out[arm] = {"target": keys[0]["target"], "overrides": dict(keys[0].get("overrides") or {})}
    return out


def _paper_cell(rep: dict, arm: str) -> str:
    """The paper's number the spec reads ``arm`` against; for an arm with config overrides, named as the paper's
    agent (the spec's ``[paper]`` entry is keyed by our arm, and the paper's table may hold the agent at other
    settings than the arm's overrides)."""
    paper = rep["paper"].get(arm)
    if not paper:
        return "-"
    cell = f"{paper[0]:.1f} ± {paper[1]:.1f}"
    setting = rep.get("arm_settings", {}).get(arm)
    if setting and setting["overrides"]:
        ours = ", ".join(f"{k} = {v}" for k, v in sorted(setting["overrides"].items()))
        cell += (f" (the paper's {md(setting['target'])} at the settings of its table, which the spec's description "
                 f"gives; this arm sets {md(ours)})")
    return cell


def budget(trials: list[dict], final_step: int) -> dict:
    """The study's budget per trial (``final_step`` steps at the trials' batch size) beside the paper's
    (:data:`probe.config.defaults.PAPER_BUDGET`), with :func:`probe.stats.verdicts.budget_label`'s words;
    ``label`` is None when the trials do not record one batch size."""
    sizes = {t["record"].get("batch_size") for t in trials} - {None}
    out = {"steps": int(final_step), "batch_size": sizes.pop() if len(sizes) == 1 else None,
           "paper_steps": PAPER_BUDGET["steps"], "paper_batch_size": PAPER_BUDGET["batch_size"]}
    out["label"] = None if out["batch_size"] is None else verdicts.budget_label(
        out["steps"], out["batch_size"], out["paper_steps"], out["paper_batch_size"])
    return out


def _fmt(stat: dict) -> str:
    if stat.get("mean") is None:
        return "-"
    if stat.get("half_width") is None:
        return f"{stat['mean']:.1f} (n={stat['n']})"
    return f"{stat['mean']:.1f} ± {stat['half_width']:.1f} (n={stat['n']})"


_MARKDOWN_SPECIAL = str.maketrans({c: "\\" + c for c in "\\`*_[]|#<>&"})


def md(text) -> str:
    """``text`` (an arm, machine or study name from the files) as literal Markdown on one line: control
    characters (a newline would end the table row) shown as escapes, Markdown and HTML punctuation
    backslash-escaped, so a name can neither break the document nor inject markup."""
    text = str(text).translate(_MARKDOWN_SPECIAL)
    return "".join(c if c.isprintable() else c.encode("unicode_escape").decode() for c in text)


def _budget_lines(b: dict | None) -> list[str]:
    if not b or b.get("batch_size") is None:
        return []
    ours, theirs = b["steps"] * b["batch_size"], b["paper_steps"] * b["paper_batch_size"]
    return ["| budget per trial | steps | batch | samples |", "|---|---|---|---|",
            f"| this study | {b['steps']:,} | {b['batch_size']:,} | {ours:,} |",
            f"| the paper | {b['paper_steps']:,} | {b['paper_batch_size']:,} | {theirs:,} |", "",
            f"Every verdict below is reached {b['label']}.", ""]


def _aggregate_lines(agg: dict | None) -> list[str]:
    """The aggregates section: IQM per arm, the probability of improvement, where the profile is drawn."""
    if not agg:
        return []
    pct = int(100 * agg["confidence"])
    lines = ["", f"## Aggregates over seeds × tasks (step {agg['step']}; rliable's definitions)", "",
             f"Each arm's per-task success (%) as a seeds × tasks matrix. IQM: the mean of the middle 50 % of the "
             f"matrix's scores. Intervals: two-sided {pct} % stratified percentile bootstrap (seeds resampled with "
             f"replacement within each task, tasks fixed; {agg['iqm_resamples']:,} resamples, RandomState"
             f"({agg['seed']})). These are reported beside the verdict above and decide nothing.", "",
             f"| arm | IQM | {pct} % CI | seeds × tasks |", "|---|---|---|---|"]
    for arm, v in agg["iqm"].items():
        lines.append(f"| {md(arm)} | {v['iqm']:.1f} | [{v['ci'][0]:.1f}, {v['ci'][1]:.1f}] | "
                     f"{v['runs']} × {v['tasks']} |")
    if agg["improvement"]:
        lines.append("")
    for v in agg["improvement"]:
        lines.append(f"- probability of improvement P({md(v['a'])} > {md(v['b'])}): {v['probability']:.2f} "
                     f"[{v['ci'][0]:.2f}, {v['ci'][1]:.2f}] (per task, the share of the {v['runs_x']} × "
                     f"{v['runs_y']} pairs of seeds in which {md(v['a'])} scores higher, ties a half, averaged over "
                     f"{v['tasks']} tasks; the arms resampled independently, so the seed pairing is not used)")
    lines += ["", "The performance profile (the fraction of seeds × tasks with success above τ, with its pointwise "
              f"{pct} % band over {agg['profile_resamples']:,} resamples) is drawn in profile.png."]
    return lines


def _power_lines(p: dict | None) -> list[str]:
    sentence = power_sentence(p)
    return [] if sentence is None else [f"- {sentence}"]


def _paper_seeds(rep: dict) -> str:
    """Where the paper's numbers come from: its seeds only when the spec names them."""
    if rep.get("paper_seeds"):
        return f"over {rep['paper_seeds']} seeds at 1M steps × batch 1024"
    return "at 1M steps × batch 1024 (the spec gives no seed count for the paper's table: see its description)"


def report_markdown(rep: dict, title: str) -> str:
    """The report as Markdown: summary table (ours vs the paper), the paired difference and its verdict, tasks.
    Every name that comes from the files (arms, machines, the title) goes through :func:`md`."""
    final = str(rep["final_step"])
    arms = [md(a) for a in rep["arms"]]
    lines = [f"# {md(title)}", "",
             f"Mean ± half-width of the two-sided {int(100 * rep['confidence'])} % Student t interval over seeds, "
             f"at step {final} (success in %). The paper's numbers are its mean ± 95 % CI {_paper_seeds(rep)}.", ""]
    lines += _budget_lines(rep.get("budget"))
    lines += ["| arm | ours | seeds | paper |", "|---|---|---|---|"]
    for arm in rep["arms"]:
        lines.append(f"| {md(arm)} | {_fmt(rep['summary'][arm][final])} | {len(rep['seeds'][arm])} | "
                     f"{_paper_cell(rep, arm)} |")
    diff = rep.get("difference")
    if diff:
        def ci(c):
            return "-" if c[0] is None else f"[{c[0]:+.1f}, {c[1]:+.1f}]"

        lines += ["", f"## Paired difference {md(diff['a'])} − {md(diff['b'])} (step {diff['step']}, "
                      f"{diff['n']} paired seeds)",
                  "", f"- mean difference: {diff['mean']:+.1f} points" if diff["mean"] is not None else "- no pairs",
                  f"- paired t 95 % CI: {ci(diff['t_ci'])}",
                  f"- seed-level BCa bootstrap 95 % CI: {ci(diff['bootstrap_ci'])}",
                  f"- the paper's effect: {diff['paper_effect']:+.1f} points" if diff["paper_effect"] is not None
                  else "- the paper's effect: not given",
                  *_power_lines(diff.get("power")),
                  f"- **verdict (paired t interval): {md(diff['verdict'])}**"]
    lines += ["", f"## Per task (step {final})", "", "| task | " + " | ".join(arms) + " |",
              "|---|" + "---|" * len(rep["arms"])]
    names = sorted({n for arm in rep["arms"] for n in rep["tasks"][arm]})
    for name in names:
        lines.append(f"| {name} | " + " | ".join(_fmt(rep["tasks"][arm].get(name, {})) for arm in rep["arms"]) + " |")
    lines += _aggregate_lines(rep.get("aggregates"))
    lines += ["", "## Learning curve (mean ± t half-width per evaluation step)", "",
              "| step | " + " | ".join(arms) + " |", "|---|" + "---|" * len(rep["arms"])]
    for step in rep["steps"]:
        lines.append(f"| {step} | " + " | ".join(_fmt(rep["summary"][arm][str(step)]) for arm in rep["arms"]) + " |")
    if rep.get("skipped"):
        lines += ["", f"## Left out: {len(rep['skipped'])} malformed trial{'s' if len(rep['skipped']) != 1 else ''}",
                  ""] + [f"- {md(s['why'])}" for s in rep["skipped"]]
    wall = rep["wall"]
    if wall["trials"]:
        ran_on = "; ".join(f"{md(name)}: {n} trial{'s' if n != 1 else ''}"
                           for name, n in wall.get("machines", {}).items())
        lines += ["", "## Cost on the machine it ran on", "", f"- machines (trial.json): {ran_on or 'not recorded'}",
                  f"- training: {wall['train_wall_s_mean']:.0f} s per trial on average, "
                  f"{wall['train_wall_s_total'] / 3600:.2f} h summed over {wall['trials']} trials",
                  f"- one evaluation (all tasks × episodes): {wall['eval_wall_s_mean']:.0f} s on average"
                  if wall.get("eval_wall_s_mean") else "- evaluation: not timed"]
        if wall.get("paper_budget_s_per_trial"):
            days = wall["paper_budget_s_per_trial"] / 86400
            lines.append(f"- the paper's budget (1M steps × batch 1024, step cost taken as linear in the batch): "
                         f"~{days:.1f} days per trial, ~{days * wall['trials']:.0f} days for this study's "
                         f"{wall['trials']} trials, one trial per core")
    return "\n".join(lines) + "\n"


def write_report(dirs: list[str | Path], out: str | Path, compare: tuple[str, str] | None = None,
                 paper: dict | None = None, title: str = "probe report", planned: dict | None = None,
                 paper_seeds: int | None = None) -> dict:
    """Find the trials, compute the report, write ``report.md``, ``report.json`` and ``curves.png`` into ``out``
    (and ``profile.png``, the performance profile, when the evaluations name tasks); the report's ``skipped``
    lists the malformed trials left out; ``paper_seeds``: the seeds of the paper's table."""
    skipped: list[dict] = []
    rep = build_report(find_trials(dirs, skipped), compare, paper, planned, skipped, paper_seeds)
    out = Path(out)
    pio.write_json_atomic(out / "report.json", rep)
    pio.atomic_write(out / "report.md", lambda tmp: Path(tmp).write_text(report_markdown(rep, title)))
    learning_curves(rep, out / "curves.png", title)
    paths = [out / "report.md", out / "report.json", out / "curves.png"]
    if rep.get("aggregates"):
        paths.append(performance_profile(rep, out / "profile.png", title))
    return {"report": rep, "paths": paths}
