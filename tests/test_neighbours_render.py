"""The neighbours mp4 and PNG carry the dataset line (name, source, size) in a strip above the grid,
read back from the written files."""

from __future__ import annotations

import numpy as np
import pytest
from support.recordings import count_frames

from viz.render import BANNER, banner, write_mp4


def _qpos(n: int = 6) -> np.ndarray:
    """A standing humanoid (the model's default pose at 1.3 m) drifting along x."""
    q = np.zeros((n, 28))
    q[:, 0] = np.linspace(0, 0.2, n)
    q[:, 2] = 1.3
    q[:, 3] = 1.0
    return q


def test_banner_wraps_to_the_width():
    one = banner(1280, "humanoidmaze-medium-navigate-v0 (sample), 30030 steps")
    assert one.shape == (BANNER, 1280, 3) and one.max() > 200 and np.median(one) == 0  # white text on black
    # 22 characters a line at 160 px: the name breaks at its hyphen, then two more lines
    wrapped = banner(160, "humanoidmaze-medium-navigate-v0 (sample), 30030 steps, /data/file.npz")
    assert wrapped.shape == (BANNER * 4, 160, 3) and wrapped.shape[0] % 8 == 0


@pytest.mark.slow
def test_mp4_and_png_carry_the_dataset_line(tmp_path):
    import imageio.v2 as imageio

    rows = [[dict(qpos=_qpos(), color=(150, 150, 150), caption="ref"), dict(qpos=_qpos(4), color=(31, 119, 180))]]
    title = "humanoidmaze-medium-navigate-v0 (sample), 30030 steps"
    facts = write_mp4(tmp_path / "t.mp4", rows, fps=40, tile=(160, 120), png_frame=2, png_path=tmp_path / "t.png",
                      title=title)
    lines = banner(320, title).shape[0] // BANNER
    assert facts["size"] == [320, 120 + BANNER * lines] and facts["title"] == title
    assert count_frames(tmp_path / "t.mp4") == 6
    png = imageio.imread(tmp_path / "t.png")
    assert png.shape[:2] == (120 + BANNER * lines, 320)
    strip = png[:BANNER * lines]
    assert strip.max() > 200 and np.median(strip) < 30  # text on a black strip
    plain = write_mp4(tmp_path / "p.mp4", rows, fps=40, tile=(160, 120))
    assert plain["size"] == [320, 120] and plain["title"] is None
