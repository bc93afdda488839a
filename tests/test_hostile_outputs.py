"""Hostile output paths: what is planted where probe writes, and ``--out`` that names what probe must keep.

Every file probe writes goes through :mod:`probe.core.io`'s atomic writers: a new temp file under a fresh
random name (O_EXCL, O_NOFOLLOW), then a rename. A symlink planted at the fixed temp name a writer once used is
never written through; a destination that is a symlink, a FIFO or a directory is refused in one line (exit 2
from the CLI), never followed, never a traceback or a hang. ``probe export`` and ``probe inputs`` refuse an
``--out`` inside a run directory or naming an existing file unless ``--force``, and never replace a run's own
files. Everything is real: the tiny runs of conftest, matplotlib, torch's exporters.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from test_bad_inputs import refused

from probe.cli.main import main
from probe.core import io as pio
from probe.core.errors import ProbeError

ROOT = Path(__file__).resolve().parent.parent
POINTMAZE = "pointmaze-medium-navigate-v0"
PRECIOUS = b"precious, not probe's\n"
CHILD_TIMEOUT = 120


def in_child(setup: str, call: str, path: Path):
    """Run ``setup`` then ``call`` in a child Python on ``path`` (its ``sys.argv[1]``), a ProbeError printed and
    exit 2; the process and its non-empty stderr lines."""
    code = (setup + "import sys\nfrom probe.core.errors import ProbeError\n"
            f"try:\n    {call}\nexcept ProbeError as e:\n    print(e, file=sys.stderr); sys.exit(2)\n")
    proc = subprocess.run([sys.executable, "-c", code, str(path)], capture_output=True, text=True, cwd=ROOT,
                          env=dict(os.environ, PYTHONPATH=str(ROOT)), timeout=CHILD_TIMEOUT)
    return proc, [line for line in proc.stderr.splitlines() if line.strip()]


def outside(tmp_path: Path) -> Path:
    """A file outside the output folder that a planted link points at."""
    victim = tmp_path / "elsewhere" / "precious.txt"
    victim.parent.mkdir(parents=True, exist_ok=True)
    victim.write_bytes(PRECIOUS)
    return victim


def tiny_figure(path: Path) -> int:
    """One small UMAP panel written by :func:`viz.figures.umap_figure` to ``path``."""
    from viz.figures import umap_figure

    rng = np.random.default_rng(0)
    panels = {("dataset", "carl"): {"xy": rng.normal(size=(40, 2)), "labels": rng.integers(0, 4, 40)}}
    return umap_figure(panels, ["carl"], ["dataset"], path, ("E", "N", "W", "S"),
                       ((255, 0, 0), (0, 255, 0), (0, 0, 255), (9, 9, 9)))


def temp_leftovers(folder: Path) -> list[str]:
    """Names in ``folder`` that a writer's temp file or temp directory would leave."""
    return sorted(p.name for p in folder.iterdir() if ".tmp" in p.name and not p.is_symlink())


# ---------------------------------------------------------------- figures, through the function

def test_figure_never_writes_through_a_link_at_the_old_fixed_temp_name(tmp_path):
    """A symlink at ``.umap.png.tmp.png`` (the name the figure once wrote to) pointing outside: the outside file
    keeps its bytes, umap.png is a regular PNG (not a link), and the planted link is left as it is."""
    folder = tmp_path / "umap"
    folder.mkdir()
    victim = outside(tmp_path)
    planted = folder / ".umap.png.tmp.png"
    planted.symlink_to(victim)
    assert tiny_figure(folder / "umap.png") == 1
    png = folder / "umap.png"
    assert victim.read_bytes() == PRECIOUS
    assert not png.is_symlink() and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert planted.is_symlink() and os.readlink(planted) == str(victim)
    assert temp_leftovers(folder) == []


def test_symlinked_figure_is_refused_and_its_target_kept(tmp_path):
    """umap.png a symlink to a file outside: ProbeError naming it, the link and its target as they were."""
    folder = tmp_path / "umap"
    folder.mkdir()
    victim = outside(tmp_path)
    (folder / "umap.png").symlink_to(victim)
    with pytest.raises(ProbeError, match="umap.png is a symlink"):
        tiny_figure(folder / "umap.png")
    assert (folder / "umap.png").is_symlink() and victim.read_bytes() == PRECIOUS
    assert sorted(p.name for p in folder.iterdir()) == ["umap.png"]


def test_directory_at_the_figure_is_refused(tmp_path):
    """A directory named umap.png (with a file in it): ProbeError, the directory and its file untouched."""
    folder = tmp_path / "umap"
    (folder / "umap.png").mkdir(parents=True)
    (folder / "umap.png" / "keep.txt").write_bytes(PRECIOUS)
    with pytest.raises(ProbeError, match="umap.png is a directory, not a regular file"):
        tiny_figure(folder / "umap.png")
    assert (folder / "umap.png" / "keep.txt").read_bytes() == PRECIOUS
    assert temp_leftovers(folder) == []


def test_fifo_at_the_figure_is_refused_without_blocking(tmp_path):
    """A FIFO named umap.png, in a child process under a timeout (an open of it would block): one line, exit 2,
    no traceback, the FIFO still there."""
    folder = tmp_path / "umap"
    folder.mkdir()
    fifo = folder / "umap.png"
    os.mkfifo(fifo)
    proc, err = in_child("import sys; sys.path.insert(0, 'tests'); from test_hostile_outputs import tiny_figure\n",
                         "tiny_figure(__import__('pathlib').Path(sys.argv[1]))", fifo)
    assert proc.returncode == 2 and len(err) == 1 and "umap.png is a FIFO" in err[0], (proc.returncode, err)
    assert fifo.is_fifo() and temp_leftovers(folder) == []


# ---------------------------------------------------------------- figures, through probe umap

def test_probe_umap_refuses_a_symlinked_figure_and_writes_through_no_planted_link(capsys, tiny_pointmaze,
                                                                                  tiny_runs, tmp_path):
    """``probe umap --dest D`` with D/umap.png and D/.umap.png.tmp.png both links to files outside: exit 2, one
    line naming umap.png, both outside files byte for byte as they were, both links still links."""
    dest = tmp_path / "dest"
    dest.mkdir()
    victim, other = outside(tmp_path), tmp_path / "elsewhere" / "other.txt"
    other.write_bytes(PRECIOUS)
    (dest / "umap.png").symlink_to(victim)
    (dest / ".umap.png.tmp.png").symlink_to(other)
    argv = ["umap", "--dataset", str(tiny_pointmaze), "--out", str(tiny_runs), "--per-direction", "20",
            "--methods", "carl", "--dest", str(dest), "--no-progress"]
    refused(capsys, argv, f"{dest / 'umap.png'} is a symlink", tmp_path / "elsewhere", tiny_runs / POINTMAZE)
    assert victim.read_bytes() == PRECIOUS and other.read_bytes() == PRECIOUS
    assert (dest / "umap.png").is_symlink() and (dest / ".umap.png.tmp.png").is_symlink()
    assert not (dest / "umap.rrd").exists() and not (dest / "metrics.json").exists()


# ---------------------------------------------------------------- the other writers

@pytest.mark.parametrize("case", ["symlink", "fifo", "directory"])
def test_every_png_writer_refuses_a_bad_destination(tmp_path, case):
    """The precision plot, the report's curves and the UMAP figure: a destination that is a symlink, a FIFO or
    a directory is a ProbeError naming it; nothing outside changes and no temp file is left."""
    from viz.precision_plot import write_precision_plot

    victim = outside(tmp_path)
    folder = tmp_path / "out"
    folder.mkdir()
    writers = {"precision.png": lambda p: write_precision_plot(p, {"carl fall": [0.5, 0.25]}, {"fall": 0.1}),
               "umap.png": tiny_figure}
    says = {"symlink": "is a symlink", "fifo": "is a FIFO", "directory": "is a directory"}[case]
    for name, write in writers.items():
        path = folder / name
        {"symlink": lambda p: p.symlink_to(victim), "fifo": os.mkfifo, "directory": Path.mkdir}[case](path)
        with pytest.raises(ProbeError, match=f"{name} {says}"):
            write(path)
    assert victim.read_bytes() == PRECIOUS and temp_leftovers(folder) == []


def test_mp4_refuses_a_symlinked_png_frame_before_rendering(tmp_path):
    """write_mp4's png frame a symlink: refused before the video is started; its target and the mp4 untouched."""
    from viz.render import write_mp4

    victim = outside(tmp_path)
    png = tmp_path / "frame.png"
    png.symlink_to(victim)
    rows = [[{"qpos": np.zeros((2, 28)), "label": "a", "color": (255, 0, 0)}]]
    with pytest.raises(ProbeError, match="frame.png is a symlink"):
        write_mp4(tmp_path / "grid.mp4", rows, fps=10, tile=(32, 32), png_path=png)
    assert victim.read_bytes() == PRECIOUS and not (tmp_path / "grid.mp4").exists()


@pytest.mark.parametrize("case", ["symlink", "fifo"])
def test_inputs_file_refuses_a_bad_destination(tmp_path, case):
    """write_inputs to a symlink or a FIFO: ProbeError, nothing followed or opened."""
    from probe.analysis.encoders.inputs import whole, write_inputs

    victim = outside(tmp_path)
    path = tmp_path / "inputs.npz"
    path.symlink_to(victim) if case == "symlink" else os.mkfifo(path)
    with pytest.raises(ProbeError, match=f"inputs.npz is a {'symlink' if case == 'symlink' else 'FIFO'}"):
        write_inputs(path, {"s": whole(np.zeros((2, 2), np.float32))})
    assert victim.read_bytes() == PRECIOUS and temp_leftovers(tmp_path) == []


def test_atomic_file_hands_an_open_file_and_renames_it(tmp_path):
    """atomic_file: the writer gets an open file (nothing named to reopen); the destination appears only when
    the block ends, and an error in the block leaves the earlier file as it was."""
    path = tmp_path / "out.bin"
    with pio.atomic_file(path) as f:
        f.write(b"new")
        assert not path.exists() and temp_leftovers(tmp_path) != []
    assert path.read_bytes() == b"new" and temp_leftovers(tmp_path) == []
    with pytest.raises(RuntimeError, match="stop"), pio.atomic_file(path) as f:
        f.write(b"half")
        raise RuntimeError("stop")
    assert path.read_bytes() == b"new" and temp_leftovers(tmp_path) == []


def test_atomic_path_names_a_file_in_a_private_directory(tmp_path):
    """atomic_path (for writers that take only a name): the temp file lies in a new 0700 directory beside the
    destination, removed afterwards; a temp file swapped for a symlink by the time the writer is done is
    refused, and the link's target is not moved into place."""
    path = tmp_path / "video.mp4"
    with pio.atomic_path(path, ".tmp.mp4") as tmp:
        assert tmp.parent.parent == tmp_path and tmp.name.endswith(".tmp.mp4") and tmp.is_file()
        assert os.stat(tmp.parent).st_mode & 0o777 == 0o700
        tmp.write_bytes(b"frames")
    assert path.read_bytes() == b"frames" and temp_leftovers(tmp_path) == []
    victim = outside(tmp_path)
    with pytest.raises(ProbeError, match="is a symlink"), pio.atomic_path(path) as tmp:
        tmp.unlink()
        tmp.symlink_to(victim)
    assert path.read_bytes() == b"frames" and victim.read_bytes() == PRECIOUS and temp_leftovers(tmp_path) == []


# ---------------------------------------------------------------- probe export / probe inputs --out

@pytest.fixture()
def run_copy(tiny_runs, tmp_path) -> Path:
    """A copy of the tiny CARL run (the session's runs are never put at risk)."""
    run = tmp_path / "runs" / POINTMAZE / "carl" / "seed0"
    shutil.copytree(tiny_runs / POINTMAZE / "carl" / "seed0", run)
    return run


@pytest.mark.parametrize("force", [False, True], ids=["plain", "force"])
def test_export_never_replaces_the_runs_checkpoint(capsys, run_copy, force):
    """``probe export RUN --out RUN/checkpoint.pt``, with or without --force: exit 2, one line, the checkpoint's
    bytes (and every file of the run) unchanged."""
    before = (run_copy / "checkpoint.pt").read_bytes()
    argv = ["export", str(run_copy), "--format", "pt2", "--out", str(run_copy / "checkpoint.pt")]
    refused(capsys, argv + (["--force"] if force else []), "is a file of the run", run_copy)
    assert (run_copy / "checkpoint.pt").read_bytes() == before


def test_export_inside_a_run_needs_force(capsys, run_copy):
    """A new file inside the run directory (or a folder below it) is refused without --force; with it, written."""
    for out in (run_copy / "phi.pt2", run_copy / "sub" / "phi.pt2"):
        refused(capsys, ["export", str(run_copy), "--format", "pt2", "--out", str(out)],
                "is inside the run directory", run_copy)
        assert not out.exists()
    assert main(["export", str(run_copy), "--format", "pt2", "--out", str(run_copy / "phi.pt2"), "--force"]) == 0
    assert (run_copy / "phi.pt2").stat().st_size > 0


def test_export_through_a_symlinked_folder_into_a_run_is_refused(capsys, run_copy, tmp_path):
    """A folder outside that is a link to the run directory: still inside the run, refused."""
    (tmp_path / "alias").symlink_to(run_copy)
    refused(capsys, ["export", str(run_copy), "--format", "pt2", "--out", str(tmp_path / "alias" / "phi.pt2")],
            "is inside the run directory", run_copy)
    assert not (run_copy / "phi.pt2").exists()


def test_onnx_export_over_an_existing_file_needs_force_and_prints_no_warnings(capsys, run_copy, tmp_path):
    """An existing plain file outside any run: refused without --force (its bytes kept); with --force a child
    ``probe export`` to ONNX replaces it, exits 0 and prints nothing on stderr (torch.onnx's warnings and
    log lines silenced)."""
    out = tmp_path / "mine" / "phi.onnx"
    out.parent.mkdir()
    out.write_bytes(PRECIOUS)
    refused(capsys, ["export", str(run_copy), "--format", "onnx", "--out", str(out)], "exists; pass --force",
            out, run_copy)
    assert out.read_bytes() == PRECIOUS
    code = "import sys; from probe.cli.main import main; sys.exit(main(sys.argv[1:]))"
    proc = subprocess.run([sys.executable, "-c", code, "export", str(run_copy), "--format", "onnx", "--out",
                           str(out), "--force"], capture_output=True, text=True, cwd=ROOT, timeout=CHILD_TIMEOUT,
                          env=dict(os.environ, PYTHONPATH=str(ROOT)))
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert [line for line in proc.stderr.splitlines() if line.strip()] == []
    assert f"wrote {out} (onnx" in proc.stdout and out.read_bytes() != PRECIOUS
    assert temp_leftovers(out.parent) == []


def test_inputs_refuses_a_run_directory_and_an_existing_file_without_force(capsys, tiny_pointmaze, tiny_runs,
                                                                           run_copy, tmp_path):
    """``probe inputs umap --out``: inside a run refused, an existing file refused (bytes kept), both before
    anything is computed; --force replaces the existing file with the inputs whose sha256 it prints."""
    argv = ["inputs", "umap", "--dataset", str(tiny_pointmaze), "--runs", str(tiny_runs), "--per-direction", "20"]
    refused(capsys, argv + ["--out", str(run_copy / "inputs.npz")], "is inside the run directory", run_copy)
    refused(capsys, argv + ["--out", str(run_copy / "metrics.jsonl"), "--force"], "is a file of the run", run_copy)
    assert not (run_copy / "inputs.npz").exists()
    out = tmp_path / "inputs.npz"
    out.write_bytes(PRECIOUS)
    refused(capsys, argv + ["--out", str(out)], "exists; pass --force", out)
    assert main(argv + ["--out", str(out), "--force"]) == 0
    assert pio.sha256_file(out) in capsys.readouterr().out


def test_a_write_past_the_file_size_limit_keeps_the_earlier_file(tmp_path):
    """A child under RLIMIT_FSIZE (the kernel refuses bytes past 1 MiB, as a full disk would refuse them) writes
    2 MiB atomically over an earlier file: one line naming the file, exit 2, the earlier bytes kept, no temp."""
    path = tmp_path / "checkpoint.pt"
    path.write_bytes(PRECIOUS)
    proc, err = in_child("import resource, signal, sys\nsignal.signal(signal.SIGXFSZ, signal.SIG_IGN)\n"
                         "resource.setrlimit(resource.RLIMIT_FSIZE, (1 << 20, 1 << 20))\n"
                         "from probe.core import io as pio\n", "pio.write_bytes_atomic(sys.argv[1], b'x' * (2 << 20))",
                         path)
    assert proc.returncode == 2 and len(err) == 1, (proc.returncode, err)
    assert f"cannot write {path}: File too large" in err[0] and "kept as it was" in err[0]
    assert path.read_bytes() == PRECIOUS and temp_leftovers(tmp_path) == []
