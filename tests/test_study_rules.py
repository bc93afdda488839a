"""Each study's decision rule (studies/<id>/rule.py) on synthetic inputs, and each reader against its
committed reading, byte for byte. No test here asserts what a study found: a new result changes the
committed reading and its reader's output together."""

from __future__ import annotations

import json

import pytest
from support import STUDIES, study_module

from probe.analysis.umap import seeds as umap_seeds

U1 = study_module("u1-umap-seeds", "rule")


def _study(carl: list[float], ablations: dict[str, list[float]], random: list[float],
           hdbscan: dict[str, float]) -> tuple[dict, dict]:
    """summary and paired of a planted study: three training seeds, one UMAP seed each."""
    keys = ("kmeans_ari", "hdbscan_ari")
    methods = {"carl": carl, **ablations, "random": random}
    summary = {m: umap_seeds.summarize({s: {0: {"kmeans_ari": v, "hdbscan_ari": hdbscan.get(m, 0.0)}}
                                        for s, v in enumerate(vals)}, keys) for m, vals in methods.items()}
    paired = {m: umap_seeds.paired(summary["carl"], summary[m], keys) for m in methods if m != "carl"}
    return summary, paired


GOOD, BAD = [0.90, 0.91, 0.92], [0.10, 0.12, 0.11]
MIXED = [0.6 - 0.3, 0.6 + 0.3, 0.6 - 0.1]  # carl 0.6: diffs +0.3, -0.3, +0.1 -> interval covers 0
ABL = U1.ABLATIONS
LOW_H = {"carl": 0.8, **{a: 0.2 for a in ABL}}


def test_u1_rule_every_branch():
    """Every branch of U1's rule on planted k-means ARIs (diffs with sd 0.01 over 3 seeds are decided;
    diffs of +0.3, -0.3, +0.1 are not)."""
    v = U1.study_verdict(*_study(GOOD, {a: BAD for a in ABL}, BAD, LOW_H))
    assert v["verdict"] == "supported" and v["reference_better_than"] == list(ABL)
    # the same ARIs, but an ablation's HDBSCAN ARI above CARL's: not "supported" in full
    v = U1.study_verdict(*_study(GOOD, {a: BAD for a in ABL}, BAD, dict(LOW_H, **{ABL[0]: 0.9})))
    assert v["verdict"] == "partly supported" and not v["hdbscan_ari_above_every_ablation"]
    v = U1.study_verdict(*_study([0.6] * 3, {ABL[0]: [0.1, 0.11, 0.12], ABL[1]: MIXED, ABL[2]: MIXED}, BAD, LOW_H))
    assert v["verdict"] == "partly supported" and v["reference_better_than"] == [ABL[0]]
    v = U1.study_verdict(*_study([0.6] * 3, {a: MIXED for a in ABL}, BAD, LOW_H))
    assert v["verdict"] == "not supported" and v["per_method"][ABL[0]] == "not shown"
    v = U1.study_verdict(*_study(BAD, {ABL[0]: GOOD, ABL[1]: BAD, ABL[2]: BAD}, BAD, LOW_H))
    assert v["verdict"] == "contradicted" and v["better_than_reference"] == [ABL[0]]
    # a missing ablation, or one training seed (no interval): no verdict
    assert U1.study_verdict(*_study(GOOD, {a: BAD for a in ABL[:2]}, BAD, LOW_H)) is None
    assert U1.study_verdict(*_study(GOOD[:1], {a: BAD[:1] for a in ABL}, BAD[:1], LOW_H)) is None
    summary, paired = _study(GOOD, {a: BAD for a in ABL}, BAD, LOW_H)
    assert U1.verdict_of({"summary": {"dataset": summary}, "paired": {"dataset": paired}})["verdict"] == "supported"
    assert U1.verdict_of({"summary": {"fixed": summary}, "paired": {"fixed": paired}}) is None


def test_u1_secondary_arms_use_the_rule_with_their_reference():
    """The co-trained arm: hiql+carl against the three hiql+<ablation> agents; batch 1024: carl-b1024
    against the plain ablations."""
    summary, paired = _study(GOOD, {a: BAD for a in ABL}, BAD, LOW_H)
    def rename(d: dict, ref: str) -> dict:
        prefix = "hiql+" if ref == "hiql+carl" else ""
        return {(ref if m == "carl" else m if m == "random" else prefix + m): e for m, e in d.items()}

    v = U1.study_verdict(rename(summary, "hiql+carl"), rename(paired, "hiql+carl"), "hiql+carl")
    assert v["verdict"] == "supported" and v["reference_better_than"] == ["hiql+" + a for a in ABL]
    v = U1.study_verdict(rename(summary, "carl-b1024"), rename(paired, "carl-b1024"), "carl-b1024")
    assert v["verdict"] == "supported" and v["reference"] == "carl-b1024"
    assert U1.study_verdict(summary, paired, "carl-b1024") is None  # carl-b1024 not among the methods


@pytest.mark.parametrize("folder, reference", [
    ("u1-umap-seeds", "carl"), ("u1-umap-cotrained", "hiql+carl"), ("u1-umap-carl-b1024/partial", "carl-b1024")])
def test_u1_reader_reproduces_the_committed_readings(folder, reference):
    """U1's reader prints each arm's committed reading.txt byte for byte from its committed metrics.json."""
    metrics = json.loads((STUDIES / folder / "metrics.json").read_text())
    text = study_module("u1-umap-seeds", "read").reading(metrics, reference)
    assert text == (STUDIES / folder / "reading.txt").read_text()


def _rooms_summary(diff_ci, arm_ci, solved, base_mean=0.2, floors=(0.4, 0.2)):
    """A rooms-summary record with one pair hiql+carl − hiql and four held-out rooms."""
    return {"held_out_rooms": [1, 2, 3, 4],
            "arms": {"hiql": {"held_out_success": {"mean": base_mean, "ci95": [0.1, 0.3]},
                              "held_out_solved": {"mean": 0}},
                     "hiql+carl": {"held_out_success": {"mean": 0.8, "ci95": arm_ci},
                                   "held_out_solved": {"mean": solved}}},
            "floors": {f"floor{i}": {"mean": v} for i, v in enumerate(floors)},
            "paired": {"hiql+carl - hiql": {"held_out_success": {"ci95": diff_ci}}}}


def test_r1_rule_every_branch():
    """R1's reading: above 0 and above the best floor with 3.5 of 4 rooms solved; above 0 otherwise; covering
    0 and the paper's effect (1 − 0.2 = 0.8); covering 0 only; no interval."""
    rule = study_module("r1-rooms", "rule")

    def read(summary: dict) -> str:
        return rule.study_verdicts(summary)["hiql+carl vs hiql"]

    assert read(_rooms_summary([0.5, 0.7], [0.7, 0.9], 3.5)) == "reproduced"
    assert read(_rooms_summary([0.5, 0.7], [0.7, 0.9], 3.4)).startswith("CARL helps, below the paper")
    assert read(_rooms_summary([0.5, 0.7], [0.3, 0.9], 4)).startswith("CARL helps, below the paper")  # not above 0.4
    assert read(_rooms_summary([-0.1, 0.9], [0.3, 0.9], 0)).startswith("not reproduced (uninformative")
    assert read(_rooms_summary([-0.1, 0.3], [0.3, 0.9], 0)) == "not reproduced"
    assert read(_rooms_summary([-0.5, -0.1], [0.3, 0.9], 0)) == "not reproduced"
    assert read(_rooms_summary(None, None, 0)) == "too few seeds"
    assert rule.PAPER_SOLVED_FRACTION == 0.875


@pytest.mark.parametrize("name", ["rooms-summary.json", "rooms-summary-phi.json", "rooms-summary-both.json"])
def test_r1_reader_reproduces_the_committed_verdicts(name):
    """The committed summaries still hold the verdicts `probe rooms` wrote before the rule moved to the study:
    the reader's rule gives the same ones, and its table and verdict lines are those of rooms-stdout.txt."""
    summary = json.loads((STUDIES / "r1-rooms" / name).read_text())
    read = study_module("r1-rooms", "read")
    assert read.verdicts(summary) == summary["verdicts"]
    if name == "rooms-summary-both.json":
        stdout = (STUDIES / "r1-rooms" / "rooms-stdout.txt").read_text().splitlines()
        table = [line for line in read.reading(summary).splitlines() if line and not line.startswith("R1 verdict")]
        assert all(line in stdout for line in table)
        assert [f"verdict {p}: {t}" for p, t in read.verdicts(summary).items()] == [
            line for line in stdout if line.startswith("verdict ")]


TWO_ARM = study_module(".", "two_arm")


def test_s_rules():
    """The S studies' rule: the paired t interval against 0 and the spec's paper effect."""
    for rule in (TWO_ARM,):
        assert rule.paper_effect({"a": (13.6, 1.8), "b": (0.0, 0.0)}, "a", "b") == 13.6
        assert rule.paper_effect({"a": (13.6, 1.8)}, "a", "b") is None
        assert rule.verdict([1.0, 5.0], 13.6, "a", "b").startswith("a better than b")
        assert rule.verdict([-1.0, 15.0], 13.6, "a", "b").startswith("uninformative")
        assert rule.verdict([-1.0, 5.0], 13.6, "a", "b").startswith("no effect of the paper's size")
        assert rule.verdict([2.0, 2.0], 13.6, "a", "b").startswith("degenerate")


@pytest.mark.parametrize("study", ["s1-hgcbc-carl", "s2-hiql100-carl"])
def test_s_readers_reproduce_the_committed_readings(study):
    """Each S reader prints its committed reading.txt from the committed report.json, and the rule's verdict
    is the one `probe report` wrote there."""
    report = json.loads((STUDIES / study / "report.json").read_text())
    assert TWO_ARM.reading(report, study) == (STUDIES / study / "reading.txt").read_text()
    d = report["difference"]
    assert TWO_ARM.verdict(d["t_ci"], d["paper_effect"], d["a"], d["b"], report["budget"]["label"]) == d["verdict"]
    assert d["verdict"].endswith("at 0.5 % of the paper's steps (5,000 x 256 against 1,000,000 x 1,024; "
                                 "0.12 % of its samples)")


V1 = study_module("v1-visual-neighbours", "rule")


def _v1_entry(t95, boot95, t_abl=None, boot_abl=None, per_seed=(0.01, 0.02)) -> dict:
    """One difference of a planted V1 summary: its per-seed means and both intervals at both levels."""
    return {"per_seed": list(per_seed), "95": {"t": t95, "pooled": boot95},
            "ablation": {"t": t_abl or t95, "pooled": boot_abl or boot95}}


def _v1_summary(seeds=tuple(range(8)), random=(0.20,) * 8, oracle=0.85, ceiling_low=0.6, **diffs) -> dict:
    return {"seeds": list(seeds), "base_rate": 0.2, "agreement": {"random": {"per_seed": list(random)},
                                                                  "oracle": {"estimate": oracle}},
            "differences": {"oracle-random": _v1_entry([0.6, 0.7], [ceiling_low, 0.7]), **diffs}}


def test_v1_compare_every_branch():
    """V1's reading of A − B: a direction only where both intervals exclude 0 on the same side, the same words
    for either side; δ's size, equivalence inside (−δ, δ), disagreement, uninformative, degenerate, missing."""
    c = V1.compare
    assert c([0.01, 0.05], [0.02, 0.04], [0.01, 0.03], "a", "b", 0.03) == "a above b"
    assert c([0.04, 0.09], [0.035, 0.08], [0.05, 0.07], "a", "b", 0.03) == "a above b, by δ = 0.03 or more"
    assert c([-0.05, -0.01], [-0.04, -0.02], [-0.01, -0.03], "a", "b", 0.03) == "a below b"
    assert c([-0.09, -0.04], [-0.08, -0.03], [-0.05, -0.07], "a", "b", 0.03) == "a below b, by δ = 0.03 or more"
    assert c([-0.02, 0.02], [-0.01, 0.025], [0.01, -0.01], "a", "b", 0.03) == "no difference of δ = 0.03's size"
    assert c([0.01, 0.05], [-0.01, 0.04], [0.01, 0.03], "a", "b", 0.03).startswith("not resolved")
    assert c([-0.02, 0.08], [-0.01, 0.07], [0.01, 0.03], "a", "b", 0.03) == "uninformative"
    assert c([0.02, 0.02], [0.02, 0.02], [0.02, 0.02], "a", "b", 0.03).startswith("degenerate")
    assert c([None, None], [0.0, 0.1], [0.02], "a", "b", 0.03) == "no interval"
    assert c([0.01, 0.05], [0.02, 0.04], [0.01, None], "a", "b", 0.03) == "no interval"


def test_v1_floor_gate_every_branch():
    """Random fails when q <= 0.5 on every seed (U3's margin); the ceiling is oracle − random's lower bound > 0;
    U3's oracle margin (q >= 0.9) is read beside the gate and does not gate."""
    g = V1.floor_gate([0.2] * 8, 0.85, 0.6, 0.2)
    assert g["valid"] and g["reading"].startswith("valid") and not g["u3_oracle_passes"]
    assert abs(g["oracle_q"] - 0.8125) < 1e-12 and g["random_q"] == [0.0] * 8
    assert V1.floor_gate([0.2] * 8, 0.95, 0.6, 0.2)["u3_oracle_passes"]
    assert V1.floor_gate([0.2] * 7 + [0.61], 0.85, 0.6, 0.2)["reading"] == "not valid: random passes it"
    assert V1.floor_gate([0.2] * 7 + [None], 0.85, 0.6, 0.2)["valid"] is False
    assert V1.floor_gate([0.2] * 8, 0.85, -0.01, 0.2)["reading"] == "not valid: no ceiling above random"
    assert V1.floor_gate([0.7] * 8, 0.85, None, 0.2)["reading"].startswith("not valid: random passes it and")
    assert V1.headroom(0.5, 0.0) == 0.5 and V1.floor_gate([0.5] * 8, 0.85, 0.1, 0.0)["valid"]  # q = 0.5 fails


def test_v1_study_verdicts_gate_levels_and_interim():
    """The primary reads the 95 % intervals, the ablations their Bonferroni intervals; a failed floor turns every
    verdict into 'no verdict'; fewer than 8 seeds is interim; every verdict carries the budget."""
    up, down, wide = [0.01, 0.05], [-0.05, -0.01], [-0.02, 0.08]
    s = _v1_summary(**{"carl-random": _v1_entry(up, up),
                       "carl-single-action-carl": _v1_entry(up, up, wide, wide),
                       "carl-multi-action-idm": _v1_entry(down, down, per_seed=(-0.01, -0.03)),
                       "visual-carl-state-carl": _v1_entry(down, down, per_seed=(-0.01, -0.02))})
    v = V1.study_verdicts(s)
    assert v["carl-random"]["verdict"].startswith("supported: carl above random, at 0.2 % of the paper's steps")
    assert v["carl-single-action-carl"]["verdict"].startswith("uninformative: uninformative")
    assert v["carl-multi-action-idm"]["verdict"].startswith("contradicted: carl below multi-action-idm")
    assert v["carl-single-action-idm"]["verdict"] == "no verdict: not run"
    assert v["visual-carl-state-carl"]["verdict"].startswith("secondary, no hypothesis: visual carl below state carl")
    assert all(x["verdict"].endswith("(500,000 x 256)") for k, x in v.items() if k != "floor" and "not run" not in
               x["verdict"])
    gated = V1.study_verdicts(dict(s, agreement={"random": {"per_seed": [0.9] * 8}, "oracle": {"estimate": 0.95}}))
    assert gated["carl-random"]["verdict"].startswith("no verdict: agreement is not valid: random passes it")
    assert gated["carl-random"]["reading"] == "carl above random"
    interim = V1.study_verdicts(dict(s, seeds=[0, 1, 2]))
    assert interim["interim"].startswith("interim") and "carl-random" not in interim
    assert V1.ABLATION_CONFIDENCE == 1 - 0.05 / 3 and V1.STEP == 2000 and V1.SEEDS == tuple(range(8))
