"""``probe export``: a probe-trained φ(s, g) as an ONNX model or a ``torch.export`` program.

Both take inputs ``s`` and ``g`` (float32 [N, obs_dim], the batch dimension dynamic) and give
φ(s, g) [N, d]. The file is written atomically and read back through the loader users' files go
through (:func:`probe.analysis.encoders.load.load_encoder`), and its output is compared with the
run's own on a batch of the run's inputs width, so a file that would not give the run's
embeddings is never left behind.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from probe.core import io as pio
from probe.core.errors import ProbeError

FORMATS = ("onnx", "pt2")
CHECK_ROWS = 64
TOLERANCE = 1e-5


def _phi_module(model):
    """A torch module ``forward(s, g) -> φ(s, g)`` of a probe method or agent encoder."""
    import torch

    phi = getattr(model, "phi", model)

    class Phi(torch.nn.Module):
        """φ(s, g) of a probe run, as one module for the exporters."""

        def __init__(self):
            super().__init__()
            self.phi = phi

        def forward(self, s, g):
            """φ(s, g)."""
            return self.phi(s, g)

    return Phi().eval()


def _write(module, fmt: str, tmp: str, obs_dim: int) -> None:
    """Export ``module`` in ``fmt`` to ``tmp`` with a dynamic batch dimension."""
    import torch

    example = (torch.zeros(4, obs_dim), torch.zeros(4, obs_dim))
    batch = torch.export.Dim("batch")
    shapes = ({0: batch}, {0: batch})
    with torch.no_grad():
        if fmt == "pt2":
            torch.export.save(torch.export.export(module, example, dynamic_shapes=shapes), tmp)
        else:
            torch.onnx.export(module, example, tmp, input_names=["s", "g"], output_names=["phi"],
                              dynamic_shapes=shapes, dynamo=True, external_data=False, verbose=False)


def export_run(run: str | Path, fmt: str, dest: str | Path) -> dict:
    """Export the φ of the run directory ``run`` as ``fmt`` (onnx or pt2) to ``dest``; returns the facts
    (path, sha256, obs_dim, rep_dim, the largest difference to the run's own output on a check batch)."""
    import torch

    from probe.analysis.encoders.load import detect, load_encoder
    from probe.training.runs import load_method

    if fmt not in FORMATS:
        raise ProbeError(f"--format must be one of {', '.join(FORMATS)}, got {fmt!r}")
    dest = Path(dest)
    if dest.exists() and dest.is_dir():
        raise ProbeError(f"--out {dest} is a directory; give the file to write")
    model, cfg = load_method(Path(run))
    obs_dim = int(cfg["obs_dim"])
    module = _phi_module(model)
    rng = np.random.default_rng(0)
    s, g = (rng.normal(size=(CHECK_ROWS, obs_dim)).astype(np.float32) for _ in range(2))
    with torch.no_grad():
        want = module(torch.from_numpy(s), torch.from_numpy(g)).numpy()
    with pio.atomic_path(dest, suffix=f".{fmt}") as tmp:
        _write(module, fmt, str(tmp), obs_dim)
        payload = pio.read_bytes_bounded(tmp, pio.READ_CAPS["checkpoint"])
        if detect(dest, payload) != fmt:
            raise ProbeError(f"the exported {fmt} file is not recognised as {fmt}; nothing written")
        got = load_encoder(cfg.get("method") or cfg.get("agent"), tmp).embed(s, g)
        diff = float(np.abs(got - want).max())
        if not diff <= TOLERANCE:
            raise ProbeError(f"the exported {fmt} φ differs from the run's by {diff:.3g} (> {TOLERANCE}); nothing "
                             "written")
    return {"path": str(dest), "format": fmt, "sha256": pio.sha256_file(dest), "obs_dim": obs_dim,
            "rep_dim": int(want.shape[1]), "method": cfg.get("method") or cfg.get("agent"), "step": cfg.get("step"),
            "max_abs_diff": diff, "check_rows": CHECK_ROWS}
