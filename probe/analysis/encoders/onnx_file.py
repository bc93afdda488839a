"""Source 3: an ONNX model of φ(s, g), run on onnxruntime (CPU, or CUDA when the provider is there).

The model's inputs are named ``s`` and ``g`` (float32 [N, obs_dim]); its first output is [N, d].
The file is parsed as an ONNX protobuf first (:func:`parse`): a file that is not one, or whose
tensors live in external data files (which onnxruntime would open beside it), is refused. No
custom-op library is ever registered, so loading and running it runs no user code: ONNX holds no
pickle, and onnxruntime runs only its own kernels.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from probe.analysis.encoders.base import Encoder, file_provenance
from probe.core.errors import ProbeError

INPUT_NAMES = ("s", "g")


def parse(payload: bytes, path: Path):
    """The ``onnx.ModelProto`` of ``payload``; ProbeError when it is not an ONNX model with inputs s and g,
    or when it refers to external data."""
    import onnx
    from google.protobuf.message import DecodeError
    from onnx.external_data_helper import _get_all_tensors, uses_external_data

    try:
        model = onnx.load_model_from_string(payload)
    except (DecodeError, ValueError, RuntimeError, TypeError) as exc:
        raise ProbeError(f"{path}: not an ONNX model ({type(exc).__name__}); probe reads ONNX, a torch.export "
                         ".pt2 program or an npz embeddings file") from None
    if model.ir_version < 1 or not model.graph.node or not model.graph.output:
        raise ProbeError(f"{path}: not an ONNX model (no graph); probe reads ONNX, a torch.export .pt2 program or "
                         "an npz embeddings file")
    names = [i.name for i in model.graph.input]
    if sorted(n for n in names if n in INPUT_NAMES) != sorted(INPUT_NAMES):
        raise ProbeError(f"{path}: the ONNX model's inputs are {names}; probe feeds two, named s and g "
                         "(float32 [N, obs_dim])")
    if any(uses_external_data(t) for t in _get_all_tensors(model)):
        raise ProbeError(f"{path}: the ONNX model keeps tensors in external data files; save it as one file "
                         "(onnx.save(model, path, save_as_external_data=False))")
    return model


def _width(value_info) -> int | None:
    """The last dimension of an input or output (None when symbolic or absent)."""
    dims = value_info.type.tensor_type.shape.dim
    return int(dims[-1].dim_value) if len(dims) == 2 and dims[-1].HasField("dim_value") else None


def _rank(value_info) -> int | None:
    shape = value_info.type.tensor_type
    return len(shape.shape.dim) if shape.HasField("shape") else None


class OnnxEncoder(Encoder):
    """An ONNX φ(s, g) on an onnxruntime InferenceSession."""

    kind = "onnx"

    def __init__(self, name: str, path: str | Path, payload: bytes, sha256: str, device: str = "cpu"):
        path = Path(path)
        model = parse(payload, path)
        inputs = {i.name: i for i in model.graph.input}
        widths = {_width(inputs[n]) for n in INPUT_NAMES} - {None}
        for n in INPUT_NAMES:
            if _rank(inputs[n]) not in (None, 2):
                raise ProbeError(f"{path}: the ONNX model's input {n} has rank {_rank(inputs[n])}; probe feeds "
                                 "[N, obs_dim]")
        if len(widths) > 1:
            raise ProbeError(f"{path}: the ONNX model's inputs s and g have different widths {sorted(widths)}")
        out = model.graph.output[0]
        if _rank(out) not in (None, 2):
            raise ProbeError(f"{path}: the ONNX model's output {out.name} has rank {_rank(out)}; expected [N, d]")
        super().__init__(name, next(iter(widths), None), _width(out), file_provenance("onnx", path, sha256))
        self.session = _session(payload, path, device)
        self.device = device

    def forward(self, s: np.ndarray, g: np.ndarray, device: str) -> np.ndarray:
        """One batch through the session (its first output)."""
        try:
            return self.session.run(None, {"s": np.ascontiguousarray(s, np.float32),
                                           "g": np.ascontiguousarray(g, np.float32)})[0]
        except Exception as exc:  # onnxruntime raises its own types for shape and type errors
            first = str(exc).splitlines()[0][:200] if str(exc) else type(exc).__name__
            raise ProbeError(f"{self.describe()} failed on a batch of {len(s)} pairs of width {s.shape[1]}: "
                             f"{first}") from None


def _session(payload: bytes, path: Path, device: str):
    """An InferenceSession of the model bytes: CUDA first when asked for and present, else CPU."""
    import onnxruntime as ort

    providers = ["CPUExecutionProvider"]
    if device.startswith("cuda") and "CUDAExecutionProvider" in ort.get_available_providers():
        providers.insert(0, "CUDAExecutionProvider")
    options = ort.SessionOptions()
    options.log_severity_level = 3  # errors only: its warnings are about graph rewrites
    try:
        return ort.InferenceSession(payload, sess_options=options, providers=providers)
    except Exception as exc:  # an invalid graph: onnxruntime's own exception types
        first = str(exc).splitlines()[0][:200] if str(exc) else type(exc).__name__
        raise ProbeError(f"{path}: onnxruntime cannot load the model: {first}") from None
