"""probe sweep on local Ray and probe report: resume after a kill, an isolated failure, statistics by hand."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch
from support import agent_sweep_spec

from probe.core.errors import ProbeError
from probe.experiments import report
from probe.experiments.sweep_spec import load_spec, parse_seeds
from probe.stats import verdicts
from probe.stats.power import paired_t_power
from probe.training.runs import load_checkpoint

DATASET = "pointmaze-medium-navigate-v0"


def _spec(tmp_path: Path, dataset: Path, name: str, out: Path, extra_arms: str = "") -> Path:
    path = tmp_path / f"{name}.toml"
    path.write_text(agent_sweep_spec(name, dataset, out, agents=("hgcbc", "hgcbc+carl"), seeds="0-1", steps=50,
                                     eval_every=25, extra='compare = ["hgcbc+carl", "hgcbc"]\n' + extra_arms))
    return path


def _sweep(spec: Path, timeout: float = 600, **popen):
    return subprocess.Popen([sys.executable, "-m", "probe", "sweep", str(spec), "--workers", "2"],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            env=dict(os.environ, OMP_NUM_THREADS="1"), **popen)


def _files(out: Path) -> dict:
    """Every finished trial's evaluation records and checkpoint weights."""
    found = {}
    for trial in sorted(t.parent for t in (out / DATASET).glob("*/seed*/trial.json")):
        evals = {p.name: {k: v for k, v in json.loads(p.read_text()).items() if k != "wall_s"}
                 for p in sorted(trial.glob("eval_step*.json"))}
        found[f"{trial.parent.name}/{trial.name}"] = (evals, load_checkpoint(trial / "checkpoint.pt")["model"])
    return found


@pytest.mark.slow
def test_sweep_resumes_after_a_kill_and_isolates_a_failure(tmp_path, tiny_pointmaze):
    bad_arm = '[[arms]]\nname = "hgcbc-badk"\nagent = "hgcbc+carl"\n'
    # uninterrupted, with one arm whose every trial fails in its worker: a corrupt checkpoint where each of its
    # trials resumes (a config that fails every trial is refused before Ray starts; see test_hostile_specs.py)
    full = tmp_path / "full"
    for seed in (0, 1):
        (full / DATASET / "hgcbc-badk" / f"seed{seed}").mkdir(parents=True)
        (full / DATASET / "hgcbc-badk" / f"seed{seed}" / "checkpoint.pt").write_bytes(b"not a checkpoint")
    spec_full = _spec(tmp_path, tiny_pointmaze, "full", full, bad_arm)
    proc = _sweep(spec_full)
    out, _ = proc.communicate(timeout=900)
    assert proc.returncode == 1, out
    assert out.count("failed: hgcbc-badk/seed") >= 2 and "4/6 done" in out, out
    assert "Traceback" not in out
    # trials run at the sweep's own priority, not at Ray's default worker niceness of 15
    record = json.loads((full / DATASET / "hgcbc" / "seed0" / "trial.json").read_text())
    assert record["niceness"] == os.nice(0), record
    from probe.core.devices import cpu_flags, cpu_model
    assert record["machine"] == cpu_model() and record["machine"].endswith(f"{os.cpu_count()} cores")
    assert record["cpu_flags"] == cpu_flags() and isinstance(record["code"]["dirty"], bool)
    # killed mid-way, then rerun
    killed = tmp_path / "killed"
    spec_killed = _spec(tmp_path, tiny_pointmaze, "killed", killed)
    proc = _sweep(spec_killed, start_new_session=True)
    deadline = time.time() + 600
    while time.time() < deadline and not list((killed / DATASET).glob("*/seed*/eval_step25.json")):
        time.sleep(0.5)
    assert list((killed / DATASET).glob("*/seed*/eval_step25.json")), "no trial got to its first evaluation"
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait(timeout=60)
    time.sleep(2)
    finished_before = len(list((killed / DATASET).glob("*/seed*/trial.json")))
    assert finished_before < 4
    proc = _sweep(spec_killed)
    out, _ = proc.communicate(timeout=900)
    assert proc.returncode == 0, out
    assert f"{finished_before} already finished" in out and "4/4 done" in out, out
    # the same results as the uninterrupted sweep, bit for bit
    a, b = _files(full), _files(killed)
    assert set(b) == {"hgcbc/seed0", "hgcbc/seed1", "hgcbc+carl/seed0", "hgcbc+carl/seed1"} <= set(a)
    for label in b:
        assert a[label][0] == b[label][0], label
        for key in b[label][1]:
            assert torch.equal(a[label][1][key], b[label][1][key]), (label, key)
    # a failed trial leaves no trial.json, so a third run skips every finished trial and runs the failing ones again
    assert not list((full / DATASET / "hgcbc-badk").glob("seed*/trial.json"))
    assert len(list((full / DATASET).glob("*/seed*/trial.json"))) == 4
    proc = _sweep(spec_full)
    out, _ = proc.communicate(timeout=900)
    assert "4 already finished, 2 to run" in out and proc.returncode == 1, out
    # the report reads the trials
    rep = report.build_report(report.find_trials([killed]), ("hgcbc+carl", "hgcbc"))
    assert rep["final_step"] == 50 and rep["difference"]["n"] == 2


def _write_trial(root: Path, arm: str, seed: int, successes: dict[int, float]) -> None:
    d = root / DATASET / arm / f"seed{seed}"
    d.mkdir(parents=True)
    for step, s in successes.items():
        tasks = [{"task_id": 1, "success": s}, {"task_id": 2, "success": s}]
        (d / f"eval_step{step}.json").write_text(json.dumps({"step": step, "overall_success": s, "tasks": tasks}))
    machine = {"machine": "Test CPU, 2 cores"} if seed else {}  # seed 0 from before trial.json recorded it
    (d / "trial.json").write_text(json.dumps({"status": "done", "arm": arm, "seed": seed, "train_wall_s": 10.0,
                                              **machine}))


def test_report_statistics_match_a_hand_computation(tmp_path):
    a = [0.10, 0.30, 0.20, 0.45]
    b = [0.05, 0.10, 0.20, 0.15]
    for seed, (x, y) in enumerate(zip(a, b)):
        _write_trial(tmp_path, "carl", seed, {100: x / 2, 200: x})
        _write_trial(tmp_path, "base", seed, {100: y / 2, 200: y})
    rep = report.build_report(report.find_trials([tmp_path]), ("carl", "base"),
                              {"carl": (30.0, 5.0), "base": (0.0, 1.0)})
    # per-arm mean and t interval, by hand: mean ± t_{0.975, n-1} · sd / sqrt(n)
    t3 = 3.182446305284263  # Student t 0.975 quantile, 3 degrees of freedom
    xs = [100 * v for v in a]
    mean = sum(xs) / 4
    sd = math.sqrt(sum((v - mean) ** 2 for v in xs) / 3)
    stat = rep["summary"]["carl"]["200"]
    assert stat["mean"] == pytest.approx(mean) and stat["sd"] == pytest.approx(sd)
    assert stat["half_width"] == pytest.approx(t3 * sd / 2)
    # paired difference
    d = [100 * (x - y) for x, y in zip(a, b)]
    dm = sum(d) / 4
    dsd = math.sqrt(sum((v - dm) ** 2 for v in d) / 3)
    diff = rep["difference"]
    assert diff["mean"] == pytest.approx(dm) and diff["n"] == 4
    assert diff["t_ci"] == pytest.approx([dm - t3 * dsd / 2, dm + t3 * dsd / 2])
    lo, hi = diff["bootstrap_ci"]
    assert min(d) <= lo < dm < hi <= max(d)  # a bootstrap interval of the mean lies within the data
    assert diff["paper_effect"] == 30.0
    assert diff["verdict"] == verdicts.read(diff["t_ci"], 30.0, "carl", "base")
    assert rep["tasks"]["carl"]["task1"]["mean"] == pytest.approx(mean)
    md = report.report_markdown(rep, "hand")
    assert f"{dm:+.1f} points" in md and "30.0 ± 5.0" in md
    assert rep["wall"]["machines"] == {"not recorded": 2, "Test CPU, 2 cores": 6}
    assert "machines (trial.json): not recorded: 2 trials; Test CPU, 2 cores: 6 trials" in md
    # the design's power at the paper's effect, with the study's own SD of paired differences
    power = diff["power"]
    assert power["sd"] == pytest.approx(dsd) and power["n"] == 4 and power["effect"] == 30.0
    assert power["power"] == pytest.approx(paired_t_power(30.0, dsd, 4))
    assert f"({dsd:.1f} points) as the truth (post hoc): {power['power']:.2f} at 4 seeds" in md
    # fewer finished trials than pre-registered: interim, no verdict
    interim = report.build_report(report.find_trials([tmp_path]), ("carl", "base"), None, {"trials": 16, "steps": 200})
    assert interim["difference"]["verdict"].startswith("interim: 8 of 16")
    done = report.build_report(report.find_trials([tmp_path]), ("carl", "base"), None, {"trials": 8, "steps": 200})
    assert not done["difference"]["verdict"].startswith("interim")


def test_the_report_names_the_papers_seed_count_only_when_the_spec_gives_it(tmp_path):
    """S3's table in the paper is over 3 seeds, not the 8 the header once assumed for every study."""
    for seed in range(2):
        _write_trial(tmp_path, "carl", seed, {100: 0.2 + seed / 10})
        _write_trial(tmp_path, "base", seed, {100: 0.1})
    for record in tmp_path.glob(f"{DATASET}/*/seed*/trial.json"):  # steps and batch: the paper-budget line
        record.write_text(json.dumps(dict(json.loads(record.read_text()), steps=100, batch_size=32)))
    spec = _spec(tmp_path, Path("d.npz"), "p", tmp_path)
    spec.write_text(spec.read_text() + '[paper]\nhgcbc = [36.3, 11.6]\nseeds = 3\n')
    loaded = load_spec(spec)
    assert loaded.paper == {"hgcbc": (36.3, 11.6)} and loaded.paper_seeds == 3
    trials = report.find_trials([tmp_path])
    md = report.report_markdown(report.build_report(trials, paper=loaded.paper, paper_seeds=3), "p")
    assert "The paper's numbers are its mean ± 95 % CI over 3 seeds at 1M steps × batch 1024." in md
    md = report.report_markdown(report.build_report(trials), "p")
    assert "over 8 seeds" not in md and "the spec gives no seed count for the paper's table" in md
    assert "days for this study's 4 trials, one trial per core" in md
    for bad in ("3.5", "0", "true", '"three"'):
        spec.write_text(spec.read_text().rsplit("seeds = ", 1)[0] + f"seeds = {bad}\n")
        with pytest.raises(ProbeError, match="\\[paper\\] seeds must be the paper's seed count"):
            load_spec(spec)


def test_report_reads_its_interval_in_the_verdict_words():
    """report.json's verdict is probe.stats.verdicts' reading (every word: tests/test_stats.py)."""
    assert verdicts.read([-3.0, 4.0], 10.0, "A", "B").startswith("no effect of the paper's size")


def test_spec_errors_are_one_line(tmp_path):
    assert parse_seeds("0-3,7") == (0, 1, 2, 3, 7)
    for bad in ("a,b", "3-1", "-1", "99999999999999999999"):
        with pytest.raises(ProbeError):
            parse_seeds(bad)
    cases = {
        'name = "x"\nsteps = 10\nagents = ["hiql", "nosuch"]\n': "unknown agent 'nosuch'",
        'name = "x"\nsteps = 0\nagents = ["hiql"]\n': "steps must be an integer",
        'name = "x"\nsteps = 10\nagents = ["hiql"]\n[overrides]\nseed = 3\n': "may not set 'seed'",
        'name = "x"\nsteps = 10\n[[arms]]\nname = "../up"\nagent = "hiql"\n': "arm name",
        'name = "x"\nsteps = 10\nagents = ["hiql"]\nbogus = 1\n': "unknown key 'bogus'",
        'name = "x"\nsteps = 10\nagents = ["hiql"]\ncompare = ["hiql", "hgcbc"]\n': "compare must name two arms",
        'steps = [': "not a valid TOML file",
    }
    for text, message in cases.items():
        path = tmp_path / "s.toml"
        path.write_text(text)
        with pytest.raises(ProbeError, match=message.replace("(", r"\(").replace(")", r"\)")):
            load_spec(path)
    with pytest.raises(ProbeError, match="sweep spec not found"):
        load_spec(tmp_path / "missing.toml")
    assert np.all(np.array(load_spec(_spec(tmp_path, Path("d.npz"), "ok", tmp_path)).eval_steps()) == [25, 50])


@pytest.mark.slow
def test_vectorised_trials_match_separate_trials(tmp_path, tiny_pointmaze):
    """--vectorize: an arm's seeds as one batched model give each seed's separate trial (fp tolerance)."""
    from probe.experiments import sweep

    results = {}
    for mode in ("separate", "vectorised"):
        spec = load_spec(_spec(tmp_path, tiny_pointmaze, mode, tmp_path / mode))
        ref, family_name = sweep.dataset_for(spec, progress=False)
        sha = sweep.pio.sha256_file(ref.train_path)
        trials = [t for t in spec.trials() if t.arm.name == "hgcbc+carl"]
        groups = sweep.task_groups(spec.trials(), vectorize=mode == "vectorised")
        expected = ([["hgcbc/seed0", "hgcbc/seed1"], ["hgcbc+carl/seed0", "hgcbc+carl/seed1"]]
                    if mode == "vectorised" else [[t.label] for t in spec.trials()])
        assert [[t.label for t in g] for g in groups] == expected
        if mode == "separate":
            records = [sweep.run_trials([t], ref, family_name, sha)[0] for t in trials]
        else:
            records = sweep.run_trials(trials, ref, family_name, sha)
        assert [r["status"] for r in records] == ["done", "done"]
        results[mode] = _files(tmp_path / mode)
    for label in ("hgcbc+carl/seed0", "hgcbc+carl/seed1"):
        (evals_a, weights_a), (evals_b, weights_b) = results["separate"][label], results["vectorised"][label]
        assert evals_a.keys() == evals_b.keys() == {"eval_step25.json", "eval_step50.json"}
        for key in weights_a:
            assert torch.allclose(weights_a[key], weights_b[key], rtol=1e-4, atol=1e-5), (label, key)
    # a second call finds every trial finished; trials of two arms are refused as one group
    spec = load_spec(tmp_path / "vectorised.toml")
    ref, family_name = sweep.dataset_for(spec, progress=False)
    again = sweep.run_trials([t for t in spec.trials() if t.arm.name == "hgcbc+carl"], ref, family_name,
                             sweep.pio.sha256_file(ref.train_path))
    assert all(r["status"] == "done" for r in again)
    with pytest.raises(ProbeError, match="seeds of one arm"):
        sweep.run_trials(spec.trials()[:2], ref, family_name, sweep.pio.sha256_file(ref.train_path))


@pytest.mark.slow
def test_sweep_refuses_to_overwrite_results_of_another_dataset(tmp_path, tiny_pointmaze):
    """A committed finished trial under `results` whose key differs (here: the dataset's sha256, as when the
    dataset is regenerated on another CPU) stops the sweep with one line before Ray starts; nothing is written."""
    from probe.experiments import sweep
    from probe.experiments.sweep_spec import trial_key

    path = _spec(tmp_path, tiny_pointmaze, "guard", tmp_path / "out")
    path.write_text(path.read_text() + f'results = "{tmp_path / "committed"}"\n')
    spec = load_spec(path)
    trial = spec.trials()[0]
    sha = sweep.pio.sha256_file(tiny_pointmaze)
    committed = tmp_path / "committed" / trial.arm.name / f"seed{trial.seed}" / "trial.json"
    committed.parent.mkdir(parents=True)
    committed.write_text(json.dumps({"status": "done", "key": trial_key(trial, "9c5c80a26c35" + "0" * 52)}))
    before = committed.read_bytes()
    with pytest.raises(ProbeError, match=r"differs in dataset_sha256 \(9c5c80a26c35 there, " + sha[:12] + r" here\)"):
        sweep.run_sweep(spec, workers=1, progress=False)
    assert committed.read_bytes() == before
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").rglob("checkpoint.pt"))
    # The same key is a finished trial, not a conflict; a key that matches is skipped, not refused.
    assert sweep.changed_result(trial, "9c5c80a26c35" + "0" * 52, tmp_path / "committed") is None
    assert sweep.changed_result(spec.trials()[1], sha, tmp_path / "committed") is None
    # The CLI: the refusal is one line and exit 2; a dry run without the conflict lists what would run.
    cli = [sys.executable, "-m", "probe", "sweep", str(path), "--dry-run"]
    refused = subprocess.run(cli, capture_output=True, text=True, timeout=300)
    assert refused.returncode == 2 and "nothing ran" in refused.stderr
    assert len(refused.stderr.strip().splitlines()) == 1, refused.stderr
    committed.unlink()
    listed = subprocess.run(cli, capture_output=True, text=True, timeout=300)
    assert listed.returncode == 0, listed.stderr
    assert "4 trials, 0 already finished, 4 to run: hgcbc/seed0, hgcbc+carl/seed0" in listed.stdout
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").rglob("checkpoint.pt"))


def test_a_pythonpath_that_does_not_win_is_named(tmp_path):
    """`python -m probe` from one checkout with PYTHONPATH naming another tree runs the checkout's probe:
    the sweep says so. A PYTHONPATH naming this probe's own tree, or one without a probe, is fine."""
    from probe.experiments.sweep import shadowed_pythonpath

    other = tmp_path / "frozen"
    (other / "probe").mkdir(parents=True)
    (other / "probe" / "__init__.py").write_text("")
    msg = shadowed_pythonpath({"PYTHONPATH": f"{other}{os.pathsep}/elsewhere"})
    assert msg and str(other) in msg and "run from inside that tree" in msg
    here = Path(__file__).resolve().parents[1]
    assert shadowed_pythonpath({"PYTHONPATH": str(here)}) is None
    assert shadowed_pythonpath({"PYTHONPATH": str(tmp_path)}) is None
    assert shadowed_pythonpath({}) is None


def test_a_rerun_with_nothing_to_run_keeps_the_committed_summary(tmp_path, tiny_pointmaze):
    """Every trial already committed under `results`: nothing runs (Ray never starts), and the committed
    sweep-<name>.json, the record of the run that trained them, is not replaced by "ran 0"."""
    from probe.experiments import sweep
    from probe.experiments.sweep_spec import trial_key

    path = _spec(tmp_path, tiny_pointmaze, "again", tmp_path / "out")
    path.write_text(path.read_text() + f'results = "{tmp_path / "committed"}"\n')
    spec = load_spec(path)
    sha = sweep.pio.sha256_file(tiny_pointmaze)
    for trial in spec.trials():
        d = tmp_path / "committed" / trial.arm.name / f"seed{trial.seed}"
        d.mkdir(parents=True)
        (d / "trial.json").write_text(json.dumps({"status": "done", "arm": trial.arm.name, "seed": trial.seed,
                                                  "key": trial_key(trial, sha)}))
    committed = tmp_path / "committed" / "sweep-again.json"
    committed.write_text('{"spec": "again", "ran": 4}')
    out = sweep.run_sweep(spec, workers=1, progress=False)
    assert out["ran"] == 0 and out["skipped"] == out["done"] == 4
    assert committed.read_text() == '{"spec": "again", "ran": 4}'
    assert json.loads((tmp_path / "out" / DATASET / "sweep-again.json").read_text())["skipped"] == 4
    committed.unlink()  # with no summary there yet, the rerun writes one
    sweep.run_sweep(spec, workers=1, progress=False)
    assert json.loads(committed.read_text())["skipped"] == 4


def test_arms_keeps_a_subset_with_the_same_trial_keys(tmp_path, tiny_pointmaze):
    """`--arms` runs part of a spec; the trials it keeps have the keys of the whole spec's trials,
    so the rest resumes later as one sweep. An unknown arm is refused in one line."""
    from probe.experiments.sweep_spec import trial_key

    path = _spec(tmp_path, tiny_pointmaze, "subset", tmp_path / "out")
    whole, part = load_spec(path), load_spec(path, arms=["hgcbc+carl"])
    assert [t.label for t in part.trials()] == ["hgcbc+carl/seed0", "hgcbc+carl/seed1"]
    keys = {t.label: trial_key(t, "sha") for t in whole.trials()}
    assert all(trial_key(t, "sha") == keys[t.label] for t in part.trials())
    with pytest.raises(ProbeError, match="no arm named 'hiql'"):
        load_spec(path, arms=["hiql"])
    cli = [sys.executable, "-m", "probe", "sweep", str(path), "--dry-run"]
    listed = subprocess.run(cli + ["--arms", "hgcbc"], capture_output=True, text=True, timeout=300)
    assert listed.returncode == 0, listed.stderr
    assert "2 trials, 0 already finished, 2 to run: hgcbc/seed0, hgcbc/seed1" in listed.stdout
    refused = subprocess.run(cli + ["--arms", "nosuch"], capture_output=True, text=True, timeout=300)
    assert refused.returncode == 2 and len(refused.stderr.strip().splitlines()) == 1, refused.stderr


def test_a_trial_records_its_cpu_flags_and_whether_its_tree_was_dirty(tmp_path):
    """code_version names the commit and whether tracked files differ from it; cpu_flags the SIMD flags the
    kernels depend on (a subset of the CPU's own, in a fixed order)."""
    import subprocess

    from probe.core.devices import SIMD_FLAGS, cpu_flags
    from probe.experiments.sweep import code_version

    flags = cpu_flags()
    assert flags == [f for f in SIMD_FLAGS if f in flags]
    cpuinfo = Path("/proc/cpuinfo").read_text()
    assert all(f" {f}" in cpuinfo for f in flags)
    code = code_version()
    changed = subprocess.run(["git", "-C", code["root"], "status", "--porcelain", "--untracked-files=no"],
                             capture_output=True, text=True).stdout.strip()
    assert code["commit"] and code["dirty"] == bool(changed)
