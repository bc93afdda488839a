"""Study U2's decision rule (studies/u2-umap-symmetric/rule.py) and reader on planted metrics.json records whose
paired block is computed by probe umap's own aggregation (probe.analysis.umap.seeds): every verdict word of both
questions and the claim, mirror-image inputs giving mirror-image verdicts, no verdict under 2 paired seeds."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from support import study_module

from probe.analysis.umap import metrics as umap_metrics
from probe.analysis.umap import seeds as umap_seeds

RULE = study_module("u2-umap-symmetric", "rule")
READ = study_module("u2-umap-symmetric", "read")
ABL = RULE.ABLATIONS
SPACES = ("φ", "plane")
KEYS = tuple(key for spaces in RULE.QUESTIONS.values() for key in spaces.values())
CARL = [0.75, 0.5, 0.25]  # carl's value of every metric in training seeds 0, 1, 2 (binary fractions: see DIFFS)
DIFFS = {"above": [0.30, 0.31, 0.32], "below": [-0.30, -0.31, -0.32], "covers 0": [0.3, -0.3, 0.1],
         "zero width": [0.125, 0.125, 0.125]}  # carl - method per seed; the zero width exact in floating point
FLIP = {"above": "below", "below": "above", "covers 0": "covers 0", "zero width": "zero width"}


def record(words: dict, default: str = "covers 0", random: str = "above", seeds: int = 3,
           missing: tuple = ()) -> dict:
    """A metrics.json record: ``words[(question, space, method)]`` plants that comparison's carl − method
    difference (:data:`DIFFS`); ``missing`` (method, seed) pairs leave that method's seed out."""
    values = {"carl": {key: CARL[:seeds] for key in KEYS}}
    for method in (*ABL, "random"):
        values[method] = {}
        for question, spaces in RULE.QUESTIONS.items():
            for space, key in spaces.items():
                word = words.get((question, space, method), random if method == "random" else default)
                values[method][key] = [c - d for c, d in zip(CARL[:seeds], DIFFS[word])]
    summary = {m: umap_seeds.summarize({s: {0: {k: vals[k][s] for k in KEYS}} for s in range(seeds)
                                        if (m, s) not in missing}, KEYS) for m, vals in values.items()}
    paired = {m: umap_seeds.paired(summary["carl"], summary[m], KEYS) for m in summary if m != "carl"}
    return {"summary": {"dataset": summary}, "paired": {"dataset": paired},
            "seeds": {"run_seeds": list(range(seeds)), "umap_seeds": [0], "reference": "carl"},
            "methods": {"carl": {"step": 17000, "config": {"batch_size": 256}}}}


def everywhere(word: str, question: str | None = None) -> dict:
    """``word`` for every ablation comparison (of ``question`` only, when given)."""
    return {(q, s, a): word for q in RULE.QUESTIONS if question in (None, q) for s in SPACES for a in ABL}


def mirror(words: dict) -> dict:
    return {k: FLIP[w] for k, w in words.items()}


def verdicts_of(words: dict, **kw) -> tuple[str, str, str]:
    v = RULE.verdict_of(record(words, **kw))
    return v["questions"]["tight"]["verdict"], v["questions"]["disjoint"]["verdict"], v["claim"]


ONE_ABOVE = {("tight", "plane", ABL[1]): "above"}
CASES = [  # (planted words, tight verdict, disjoint verdict, claim)
    (everywhere("above"), "supported", "supported", "SUPPORTED"),
    (everywhere("below"), "contradicted", "contradicted", "CONTRADICTED"),
    (ONE_ABOVE, "leans supported", "unresolved", "tight: leans supported; disjoint: unresolved"),
    ({("disjoint", "φ", ABL[2]): "below"}, "unresolved", "leans contradicted",
     "tight: unresolved; disjoint: leans contradicted"),
    ({**ONE_ABOVE, ("tight", "φ", ABL[0]): "below"}, "mixed", "unresolved", "tight: mixed; disjoint: unresolved"),
    ({}, "unresolved", "unresolved", "tight: unresolved; disjoint: unresolved"),
    ({**everywhere("above", "tight"), ("disjoint", "plane", ABL[0]): "above"}, "supported", "leans supported",
     "tight: supported; disjoint: leans supported"),
    # five of six above and one covering 0 is not "supported"
    ({**everywhere("above"), ("disjoint", "plane", ABL[2]): "covers 0"}, "supported", "leans supported",
     "tight: supported; disjoint: leans supported"),
]


@pytest.mark.parametrize("words, tight, disjoint, claim", CASES)
def test_every_verdict_word_and_its_mirror_image(words, tight, disjoint, claim):
    """Each case reads as planted; the same case with every difference negated reads as its mirror image."""
    assert verdicts_of(words) == (tight, disjoint, claim)
    flipped = verdicts_of(mirror(words), default="covers 0")
    mirrored_claim = RULE.MIRROR.get(claim) or "; ".join(
        f"{part.split(': ')[0]}: {RULE.MIRROR[part.split(': ')[1]]}" for part in claim.split("; "))
    assert flipped == (RULE.MIRROR[tight], RULE.MIRROR[disjoint], mirrored_claim)


def test_mirror_symmetry_over_random_plantings():
    """Support and contradiction need the same evidence: over 40 random plantings of the 12 comparisons, negating
    every difference maps each question's verdict to its mirror word and the claim's likewise."""
    rng = np.random.default_rng(0)
    comparisons = list(itertools.product(RULE.QUESTIONS, SPACES, ABL))
    for _ in range(40):
        words = {c: str(rng.choice(["above", "below", "covers 0", "zero width"])) for c in comparisons}
        tight, disjoint, claim = verdicts_of(words)
        m_tight, m_disjoint, m_claim = verdicts_of(mirror(words))
        assert (m_tight, m_disjoint) == (RULE.MIRROR[tight], RULE.MIRROR[disjoint])
        assert m_claim == RULE.claim_verdict(m_tight, m_disjoint)


def test_interval_readings():
    """Above / below / covers 0 from the paired t interval; a zero-width interval covers 0, even away from 0."""
    paired = record({("tight", "φ", ABL[0]): "above", ("tight", "φ", ABL[1]): "below",
                     ("tight", "φ", ABL[2]): "zero width"})["paired"]["dataset"]
    key = RULE.QUESTIONS["tight"]["φ"]
    assert [RULE.interval_reading(paired[a][key]) for a in ABL] == ["above", "below", "covers 0"]
    assert paired[ABL[2]][key]["ci95"][0] == paired[ABL[2]][key]["ci95"][1] > 0
    assert RULE.interval_reading(paired[ABL[0]][RULE.QUESTIONS["tight"]["plane"]]) == "covers 0"
    assert RULE.interval_reading(None) is None and RULE.interval_reading({"ci95": None, "n": 1}) is None


def test_disjoint_is_read_higher_is_better():
    """The disjoint metrics are minus a loss (rules(): higher is better), so a CARL with the lower held-out log
    loss reads 'above'; both decision metrics are among those probe umap writes and pairs."""
    assert set(KEYS) <= set(umap_metrics.METRICS + umap_metrics.SEPARATION_METRICS)
    rules = umap_metrics.rules()["metrics"]
    assert "minus the log loss" in rules["disjoint_neg_logloss_embedding"]
    carl_loss, ablation_loss = [0.2, 0.3, 0.25], [0.9, 1.0, 0.8]  # held-out log losses: carl's lower
    keys = (RULE.QUESTIONS["disjoint"]["φ"],)
    carl = umap_seeds.summarize({s: {0: {keys[0]: -v}} for s, v in enumerate(carl_loss)}, keys)
    ablation = umap_seeds.summarize({s: {0: {keys[0]: -v}} for s, v in enumerate(ablation_loss)}, keys)
    assert RULE.interval_reading(umap_seeds.paired(carl, ablation, keys)[keys[0]]) == "above"


def test_random_is_reported_and_decides_nothing():
    v = RULE.verdict_of(record(everywhere("above"), random="below"))
    assert v["claim"] == "SUPPORTED"
    assert v["random"]["tight"] == {"φ": {"random": "below"}, "plane": {"random": "below"}}


def test_no_verdict_under_two_seeds_or_with_a_comparison_missing():
    assert RULE.verdict_of(record(everywhere("above"), seeds=1)) is None
    # one ablation paired on a single seed: that comparison has no interval, so no verdict at all
    assert RULE.verdict_of(record(everywhere("above"), missing=((ABL[1], 1), (ABL[1], 2)))) is None
    no_ablation = record(everywhere("above"))
    del no_ablation["paired"]["dataset"][ABL[0]]
    assert RULE.verdict_of(no_ablation) is None
    assert RULE.verdict_of(dict(record(everywhere("above")), seeds={"reference": "single-action-carl"})) is None
    assert RULE.verdict_of({"paired": {"fixed": {}}}) is None


def test_reader_prints_each_comparison_and_the_verdicts_with_their_budget():
    text = READ.reading(record(everywhere("above", "tight")))
    lines = text.splitlines()
    budget = "at 1.7 % of the paper's steps (17,000 x 256 against 1,000,000 x 1,024; 0.43 % of its samples)"
    assert f"tight: supported, {budget}" in lines
    assert f"disjoint: unresolved, {budget}" in lines
    assert f"claim 'tight and disjoint': tight: supported; disjoint: unresolved, {budget}" in lines
    assert sum("-> above" in line for line in lines) == 6 + 4  # tight's six, and random's four (planted above)
    assert sum(line.endswith("(not deciding)") for line in lines) == 4
    assert READ.reading(record(everywhere("above"), seeds=1)).splitlines()[-1].startswith("no verdict")


def test_power_lines_give_the_detectable_effect_of_each_comparison():
    from probe.stats.power import detectable_effect, paired_t_power

    power = study_module("u2-umap-symmetric", "power")
    lines = power.rows(record(everywhere("above")))
    assert len(lines) == 1 + 12 and all(" n 3, mean +0.310, SD 0.01, " in line for line in lines[1:])
    mde = detectable_effect(0.01, 3)
    assert paired_t_power(mde, 0.01, 3) == pytest.approx(0.8) and f"detectable at 80 %: {mde:.3f}" in lines[1]
    assert "-" == power.rows({"paired": {}})[1].split()[-1]  # a comparison missing from the file: a dash
