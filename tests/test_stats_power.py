"""Power of the paired t test: the pre-registered figures, and a simulation of the test itself."""

import numpy as np
import pytest
from scipy import stats

from probe.stats.power import design_power, paired_t_power, seeds_for_power


def test_the_preregistered_figures():
    # S2-ext's spec: SD 18.7, the paper's +18.9 -> 0.69 at 8 seeds, 0.97 at 16, 80 % at 10 (the audit)
    assert paired_t_power(18.9, 18.7, 8) == pytest.approx(0.69, abs=0.005)
    assert paired_t_power(18.9, 18.7, 16) == pytest.approx(0.97, abs=0.01)
    assert seeds_for_power(18.9, 18.7) == 10
    # S1b's spec: SD 17.5, the paper's +13.6 -> 16 seeds give 0.83; S1's observed +10.5 needs 24
    assert seeds_for_power(13.6, 17.5, n_min=16) == 16
    assert paired_t_power(13.6, 17.5, 16) == pytest.approx(0.83, abs=0.005)
    assert paired_t_power(10.5, 17.5, 16) == pytest.approx(0.61, abs=0.005) and seeds_for_power(10.5, 17.5) == 24


def test_the_power_is_the_rejection_rate_of_simulated_paired_t_tests():
    rng = np.random.default_rng(0)
    for effect, sd, n in ((1.0, 1.0, 8), (0.5, 1.0, 16), (-0.8, 2.0, 12)):
        d = rng.normal(effect, sd, (40_000, n))
        rate = float(np.mean(stats.ttest_1samp(d, 0.0, axis=1).pvalue < 0.05))
        assert paired_t_power(effect, sd, n) == pytest.approx(rate, abs=0.01)


def test_edge_cases():
    assert paired_t_power(1.0, 1.0, 1) is None and paired_t_power(1.0, 0.0, 8) is None
    assert paired_t_power(0.0, 1.0, 10) == pytest.approx(0.05)  # no effect: the test's level
    assert seeds_for_power(0.0, 1.0) is None and seeds_for_power(1e-6, 1.0, n_max=1000) is None
    p = design_power([1.0, 3.0, -2.0, 4.0], 5.0)
    assert p["n"] == 4 and p["sd"] == pytest.approx(np.std([1, 3, -2, 4], ddof=1))
    assert p["power"] == pytest.approx(paired_t_power(5.0, p["sd"], 4)) and p["seeds_for_80"] >= 4
    assert design_power([1.0, 1.0], 5.0)["power"] is None and design_power([1.0, 2.0], None)["power"] is None


def test_the_detectable_effect_is_where_the_power_reaches_80_percent():
    from probe.stats.power import detectable_effect

    e = detectable_effect(18.7, 10)
    assert paired_t_power(e, 18.7, 10) == pytest.approx(0.8, abs=1e-9)
    # S2-ext's audit figure: 10 seeds reach 80 % at the paper's +18.9 and 9 do not, so the detectable effect
    # at 10 seeds lies below +18.9 and at 9 above it
    assert e <= 18.9 < detectable_effect(18.7, 9)
    assert detectable_effect(2 * 18.7, 10) == pytest.approx(2 * e)  # in units of the SD
    assert detectable_effect(1.0, 3) > 3.0  # three seeds (t(0.975, 2) = 4.30) see only effects over 3 SDs
    assert detectable_effect(0.0, 8) is None and detectable_effect(1.0, 1) is None
