"""OGBench's visual dataset names, widths, dtype/shape policy and the memory-mapped compact loader (real files)."""

from __future__ import annotations

import pytest

from probe.core.errors import ProbeError
from probe.data import datasets


@pytest.mark.parametrize("given, name, family", [
    ("visual-humanoidmaze", "visual-humanoidmaze-medium-navigate-v0", "visual-humanoidmaze"),
    ("visual-antmaze", "visual-antmaze-medium-navigate-v0", "visual-antmaze"),
    ("visual-cube-single-play-v0", "visual-cube-single-play-v0", "visual-cube"),
    ("visual-scene-play-v0", "visual-scene-play-v0", "visual-scene"),
    ("visual-puzzle-3x3-play-v0", "visual-puzzle-3x3-play-v0", "visual-puzzle"),
])
def test_visual_names_and_families(given, name, family):
    assert datasets.canonical_name(given) == name
    assert datasets.env_family(name) == family
    assert datasets.env_name_for(name) == name.replace("-navigate", "").replace("-play", "")


def test_visual_mazes_keep_their_state_twins_widths_but_observations():
    for family in ("humanoidmaze", "antmaze"):
        state = datasets.expected_widths(family)
        visual = datasets.expected_widths("visual-" + family)
        assert visual == {k: v for k, v in state.items() if k != "observations"}


def test_a_visual_name_never_resolves_to_the_state_sample(tmp_path, monkeypatch):
    monkeypatch.setenv("PROBE_DATA", str(tmp_path))
    monkeypatch.setenv("HOME", str(tmp_path))  # no ~/.ogbench/data either
    ref = datasets.find_dataset("visual-humanoidmaze")
    assert ref is None or ref.source != "sample"


def test_unknown_visual_family_is_one_line():
    with pytest.raises(ProbeError, match="unknown env or dataset"):
        datasets.canonical_name("visual-pointmaze-medium-navigate-v0")
