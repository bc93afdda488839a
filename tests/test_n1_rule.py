"""N1's decision rule (studies/n1-neighbours/rule.py) on synthetic intervals and seed differences:
every branch of the pre-registered rule, and δ at its boundary."""

from __future__ import annotations

import pytest
from support import STUDIES, study_module

rule = study_module("n1-neighbours", "rule")


@pytest.mark.parametrize("low,high,seeds,want", [
    (0.12, 0.3, [0.2, 0.1, 0.3], "supported (δ = 0.1 or more)"),
    (0.10, 0.3, [0.2, 0.1, 0.3], "supported (δ = 0.1 or more)"),  # a lower bound at δ is enough
    (0.02, 0.3, [0.2, 0.1, 0.3], "CARL above random, smaller or unsure size"),
    (0.02, 0.3, [0.2, -0.1, 0.3], "above random on the seed mean, not on every seed"),
    (0.02, 0.3, [0.2, None, 0.3], "above random on the seed mean, not on every seed"),
    (-0.02, 0.3, [0.2, 0.1, 0.3], "uninformative"),
    (-0.02, 0.10, [0.0, 0.01, 0.02], "uninformative"),  # covers 0 and δ
    (-0.02, 0.05, [0.0, 0.01, 0.02], "no meaningful difference"),
    (-0.2, -0.01, [-0.1, -0.1, -0.1], "contradicted"),
    (None, None, [0.1], "no interval"),
    (0.05, None, [0.1], "no interval"),
])
def test_decision_rule(low, high, seeds, want):
    assert rule.verdict(low, high, seeds) == want


def test_delta_is_the_preregistered_effect_of_interest():
    assert rule.EFFECT_OF_INTEREST == 0.10
    assert rule.verdict(0.06, 0.3, [0.1, 0.1, 0.1], delta=0.05) == "supported (δ = 0.05 or more)"


def test_committed_n1_json_reproduces_from_the_committed_searches():
    """The study's summary (run_neighbours.summarise, with rule.py's verdict) over the committed
    neighbours.json of each search gives the committed n1.json, number for number."""
    import json

    here = STUDIES / "n1-neighbours"
    driver = study_module("n1-neighbours", "run_neighbours")
    n1 = json.loads((here / "n1.json").read_text())

    def reports(folder: str, key: str) -> dict:
        out = {}
        for seed in n1[key]["seeds"]:
            r = json.loads((here / folder / f"seed{seed}" / "neighbours.json").read_text())
            out[seed] = dict(r, n1_step=n1[key]["steps"][str(seed)], n1_steps=n1[key]["steps_by_method"][str(seed)])
        return out

    got = {"ablations val-best": driver.summarise(reports("ablations", "ablations val-best"),
                                                  ["carl", *driver.ABLATIONS, "random", "oracle"])}
    for n in driver.SIZES:
        got[f"data-size first{n}"] = driver.summarise(reports(f"data-size-first{n}", f"data-size first{n}"))
    for r in got.values():
        r["verdict"] = f"(secondary; rule would read: {r['verdict']})"
    assert json.loads(json.dumps(got, default=float)) == n1
