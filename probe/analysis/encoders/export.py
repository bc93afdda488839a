"""``probe export``: a probe-trained φ(s, g) as an ONNX model or a ``torch.export`` program.

Both take inputs ``s`` and ``g`` (float32 [N, obs_dim], or uint8 [N, 64, 64, 3] for a visual run's CNN
φ, whose config's ``obs_shape`` says so; the batch dimension dynamic) and give φ(s, g) [N, d].
The file is written atomically and read back through the loader users' files go
through (:func:`probe.analysis.encoders.load.load_encoder`), and its output is compared with the
run's own on a batch of the run's inputs width, so a file that would not give the run's
embeddings is never left behind.
"""

from __future__ import annotations

import contextlib
import logging
import os
import warnings
from pathlib import Path

import numpy as np

from probe.analysis.encoders import layout
from probe.analysis.encoders.load import detect, load_encoder
from probe.config import schema
from probe.core import io as pio
from probe.core.errors import ProbeError

FORMATS = ("onnx", "pt2")
CHECK_ROWS = 64
TOLERANCE = 1e-5
# A directory holding one of these is a run directory (probe.training.runs writes them); nothing is written
# there without --force, and RUN_FILES (what loading and resuming a run read) never.
RUN_MARKERS = ("checkpoint.pt", "metrics.jsonl")
RUN_FILES = ("checkpoint.pt", "config.json", "metrics.jsonl", ".lock", "embeddings.npy", "embeddings.json")
_EXPORTER_LOGGERS = ("torch.onnx", "torch.export", "torch._export", "onnxscript")


def _phi_module(model):
    """A torch module ``forward(s, g) -> φ(s, g)`` of a probe method or agent encoder."""
    # torch (~0.7 s) only to export: probe encoders inputs imports this module (check_out) without it
    import torch

    phi = getattr(model, "phi", None)
    if not isinstance(phi, torch.nn.Module):  # a module with embed(s, g) only, or φ itself
        phi = model

    class Phi(torch.nn.Module):
        """φ(s, g) of a probe run, as one module for the exporters."""

        def __init__(self):
            super().__init__()
            self.phi = phi

        def forward(self, s, g):
            """φ(s, g): the module's ``embed`` where φ is not a module of its own, else its call."""
            if self.phi is model and hasattr(model, "embed"):
                return self.phi.embed(s, g)
            return self.phi(s, g)

    return Phi().eval()


@contextlib.contextmanager
def _quiet_exporter():
    """torch.onnx's warnings and log lines (torchvision ops it skips, a deprecated tree spec, an axis name it drops)
    silenced for one export: they are notes to torch's developers, not to the user, and the file is checked
    against the run's φ after."""
    loggers = [logging.getLogger(name) for name in _EXPORTER_LOGGERS]
    levels = [logger.level for logger in loggers]
    try:
        for logger in loggers:
            logger.setLevel(logging.ERROR)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            yield
    finally:
        for logger, level in zip(loggers, levels):
            logger.setLevel(level)


def _write(module, fmt: str, tmp: str, shape: tuple[int, ...], dtype) -> None:
    """Export ``module`` in ``fmt`` to ``tmp``: inputs s, g of rows ``shape`` and ``dtype``, the batch dynamic."""
    # torch (~0.7 s) only to export: probe encoders inputs imports this module (check_out) without it
    import torch

    example = tuple(torch.zeros(4, *shape, dtype=torch.from_numpy(np.zeros(0, dtype)).dtype) for _ in range(2))
    batch = torch.export.Dim("batch")
    shapes = ({0: batch}, {0: batch})
    with torch.no_grad(), _quiet_exporter():
        if fmt == "pt2":
            torch.export.save(torch.export.export(module, example, dynamic_shapes=shapes), tmp)
        else:
            torch.onnx.export(module, example, tmp, input_names=["s", "g"], output_names=["phi"],
                              dynamic_shapes=shapes, dynamo=True, external_data=False, verbose=False)


def _run_dir_holding(place: Path, runs: tuple[Path, ...]) -> Path | None:
    """The run directory that is the directory ``place`` or one above it: one of ``runs``, or one holding a
    :data:`RUN_MARKERS` file (symlinked directories resolved, so a link into a run counts as inside it)."""
    place = Path(os.path.abspath(place))
    resolved = {Path(os.path.realpath(r)) for r in runs}
    for where in dict.fromkeys([place, Path(os.path.realpath(place))]):  # as named, then with links resolved
        for above in (where, *where.parents):
            if above in resolved or any(os.path.lexists(above / name) for name in RUN_MARKERS):
                return above
    return None


def check_out(dest: str | Path, force: bool = False, runs: tuple[str | Path, ...] = (), what: str = "--out") -> Path:
    """``dest`` when a new file may be written there: ProbeError (nothing touched) when it is a directory, a
    symlink or not a regular file, when it is a file of a run (:data:`RUN_FILES`) or any path inside a run
    directory (one of ``runs``, or a directory holding a :data:`RUN_MARKERS` file, or below one), or when a file
    is already there. ``force`` allows an existing file and a place inside a run, never a run's own files."""
    dest = Path(dest)
    if os.path.isdir(dest):
        raise ProbeError(f"{what} {dest} is a directory; give the file to write")
    exists = pio.check_regular(dest)  # a symlink, a FIFO or a device: refused with or without force
    run = _run_dir_holding(dest.parent, tuple(Path(r) for r in runs))
    if run is not None and dest.name in RUN_FILES and os.path.realpath(dest.parent) == os.path.realpath(run):
        raise ProbeError(f"{what} {dest} is a file of the run {run}, which probe never replaces (nothing was "
                         "written); write elsewhere")
    if run is not None and not force:
        raise ProbeError(f"{what} {dest} is inside the run directory {run}; write elsewhere, or pass --force to "
                         "write there (nothing was written)")
    if exists and not force:
        raise ProbeError(f"{what} {dest} exists; pass --force to replace it, or give another --out (it is kept as "
                         "it was)")
    return dest


def input_shape(model, cfg: dict) -> tuple[int, ...]:
    """The shape of one row of s (and of g) that φ takes: the config's ``obs_shape`` when it is a frame
    ([64, 64, 3]: a visual run), else the model's own ``obs_shape`` attribute when it has one, else
    ``(obs_dim,)``; ProbeError for an image shape other than the image contract's."""
    shape = cfg.get("obs_shape") or getattr(model, "obs_shape", None) or (cfg.get("obs_dim"),)
    shape = tuple(int(d) for d in shape)
    if len(shape) == 3 and shape != layout.IMAGE_SHAPE:
        raise ProbeError(f"the run's frames are {list(shape)}; probe's image encoders take {layout.IMAGE_CONTRACT}")
    if len(shape) not in (1, 3):
        raise ProbeError(f"the run's observations have shape {list(shape)}; probe exports states [obs_dim] or "
                         "frames [64, 64, 3]")
    return shape


def check_pairs(shape: tuple[int, ...], rows: int = CHECK_ROWS) -> tuple[np.ndarray, np.ndarray]:
    """``rows`` check pairs of rows of ``shape``, seeded: standard normal float32 states, or uniform uint8 frames."""
    rng = np.random.default_rng(0)
    if len(shape) == 3:
        return tuple(rng.integers(0, 256, size=(rows, *shape), dtype=np.uint8) for _ in range(2))
    return tuple(rng.normal(size=(rows, *shape)).astype(np.float32) for _ in range(2))


def export_module(model, fmt: str, dest: str | Path, shape: tuple[int, ...], name: str) -> dict:
    """Export φ of ``model`` (a probe method or agent, or any module with ``phi(s, g)``, ``embed(s, g)`` or
    ``forward(s, g)``) whose rows have ``shape`` (:func:`input_shape`) as ``fmt`` to ``dest``, written atomically
    and kept only when, read back through :func:`probe.analysis.encoders.load.load_encoder`, it gives φ's own output
    on :data:`CHECK_ROWS` pairs within :data:`TOLERANCE`; returns the facts (path, sha256, input shape and dtype,
    rep_dim, the largest difference). ``dest`` is not checked here (:func:`check_out`)."""
    # torch (~0.7 s) only to export: probe encoders inputs imports this module (check_out) without it
    import torch

    if fmt not in FORMATS:
        raise ProbeError(f"--format must be one of {', '.join(FORMATS)}, got {fmt!r}")
    module = _phi_module(model)
    s, g = check_pairs(shape)
    with torch.no_grad():
        want = module(torch.from_numpy(s), torch.from_numpy(g)).float().numpy()
    with pio.atomic_path(Path(dest), suffix=f".{fmt}") as tmp:
        _write(module, fmt, str(tmp), shape, s.dtype)
        payload = pio.read_bytes_bounded(tmp, pio.READ_CAPS["checkpoint"])
        if detect(Path(dest), payload) != fmt:
            raise ProbeError(f"the exported {fmt} file is not recognised as {fmt}; nothing written")
        # the temp file is the program torch.export just wrote here, so running it is running probe's own code
        got = load_encoder(name, tmp, trust_code=True).embed(s, g)
        diff = float(np.abs(got - want).max())
        if not diff <= TOLERANCE:
            raise ProbeError(f"the exported {fmt} φ differs from the run's by {diff:.3g} (> {TOLERANCE}); nothing "
                             "written")
    return {"path": str(dest), "format": fmt, "sha256": pio.sha256_file(dest), "input_shape": list(shape),
            "input_dtype": s.dtype.name, "obs_dim": int(np.prod(shape)), "rep_dim": int(want.shape[1]),
            "max_abs_diff": diff, "check_rows": CHECK_ROWS}


def export_run(run: str | Path, fmt: str, dest: str | Path, force: bool = False) -> dict:
    """Export the φ of the run directory ``run`` as ``fmt`` (onnx or pt2) to ``dest`` (:func:`export_module`);
    returns the facts (path, sha256, input shape, rep_dim, the largest difference to the run's own output on a
    check batch, the method and step).

    ``dest`` is checked first (:func:`check_out`): a file already there or a place inside a run directory is a
    ProbeError unless ``force``; a run's own files never are written."""
    # torch (~0.7 s) only to export: probe encoders inputs imports this module (check_out) without it
    from probe.training.runs import load_method

    if fmt not in FORMATS:
        raise ProbeError(f"--format must be one of {', '.join(FORMATS)}, got {fmt!r}")
    dest = check_out(dest, force, runs=(Path(run),))
    model, cfg = load_method(Path(run))
    facts = export_module(model, fmt, dest, input_shape(model, cfg), schema.run_name(cfg))
    return {**facts, "method": schema.run_name(cfg), "step": cfg.get("step")}
