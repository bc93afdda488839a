"""Source 3: an ONNX model of φ(s, g), run on onnxruntime (CPU, or CUDA when the provider is there).

The model's inputs are named ``s`` and ``g``, float32 [N, obs_dim] or, for an image encoder, uint8
[N, 64, 64, 3] (the graph inputs' declared type and shape decide: :func:`input_layout`); its first
output is [N, d].
The file is parsed as an ONNX protobuf first (:func:`parse`): a file that is not one is refused,
and so is one in which any tensor (an initializer, a sparse initializer's values or indices, any
node attribute, in subgraphs, functions and training graphs too) lives in external data, which
onnxruntime would read from files beside the model or the working directory. No custom-op library
is ever registered, so loading and running it runs no user code: ONNX holds no pickle, and
onnxruntime runs only its own kernels. A graph can still ask for unbounded work (a ``Loop`` of
10^15 iterations) or memory (an ``Expand`` to a huge width), so the model first embeds one pair
under a time limit (:data:`PROBE_SECONDS`) and its output width is capped before any batch runs
(an image encoder: one image pair).
"""

from __future__ import annotations

import threading
from pathlib import Path

import numpy as np

from probe.analysis.encoders import layout
from probe.analysis.encoders.base import Encoder, file_provenance
from probe.core.errors import ProbeError

INPUT_NAMES = ("s", "g")
PROBE_SECONDS = 30.0  # one pair through φ: a real encoder takes milliseconds
MAX_OUT_WIDTH = 65_536  # the paper's φ has 10-100 dimensions; [8,192 x 65,536] float32 is 2 GiB per batch
QUIET = 4  # onnxruntime's log severity "fatal": its own error lines would repeat probe's one line


def external_tensor(model) -> str | None:
    """The name of the first tensor anywhere in ``model`` (every message field, walked without recursion) whose
    data lives outside the file: ``data_location`` EXTERNAL or an ``external_data`` entry; None when none does."""
    # onnx/onnxruntime (optional, heavy) only for an .onnx encoder: encoders.load imports every encoder kind
    import onnx

    stack = [model]
    while stack:
        message = stack.pop()
        if isinstance(message, onnx.TensorProto) and (
                message.data_location == onnx.TensorProto.EXTERNAL or len(message.external_data)):
            return message.name or "(unnamed)"
        for field, value in message.ListFields():
            if field.type != field.TYPE_MESSAGE:
                continue
            if hasattr(value, "ListFields"):
                stack.append(value)
            else:  # a repeated field of messages
                stack.extend(value)
    return None


def parse(payload: bytes, path: Path):
    """The ``onnx.ModelProto`` of ``payload``; ProbeError when it is not an ONNX model with inputs s and g,
    or when it refers to external data."""
    # onnx/onnxruntime (optional, heavy) only for an .onnx encoder: encoders.load imports every encoder kind
    import onnx
    from google.protobuf.message import DecodeError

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
                         f"({layout.STATE_CONTRACT}, or {layout.IMAGE_CONTRACT} for images)")
    name = external_tensor(model)
    if name is not None:
        raise ProbeError(f"{path}: the ONNX model keeps tensor {name[:60]!r} in an external data file, which "
                         "probe never opens; save it as one file (onnx.save(model, path, save_as_external_data=False))")
    return model


def _width(value_info) -> int | None:
    """The last dimension of an input or output (None when symbolic or absent)."""
    dims = value_info.type.tensor_type.shape.dim
    return int(dims[-1].dim_value) if len(dims) == 2 and dims[-1].HasField("dim_value") else None


def _rank(value_info) -> int | None:
    shape = value_info.type.tensor_type
    return len(shape.shape.dim) if shape.HasField("shape") else None


def input_layout(value_info, path: Path) -> bool:
    """Whether a graph input is an image input (uint8 [N, 64, 64, 3]) or a state input, by its declared element type
    and shape (:func:`probe.analysis.encoders.layout.classify`); ProbeError for another layout."""
    # onnx/onnxruntime (optional, heavy) only for an .onnx encoder: encoders.load imports every encoder kind
    import onnx

    tensor = value_info.type.tensor_type
    try:
        dtype = onnx.helper.tensor_dtype_to_np_dtype(tensor.elem_type) if tensor.elem_type else None
    except (KeyError, ValueError, TypeError):
        dtype = None
    shape = [int(d.dim_value) if d.HasField("dim_value") else None for d in tensor.shape.dim] \
        if tensor.HasField("shape") else None
    return layout.classify(dtype, shape, f"{path}: the ONNX model's input {value_info.name}")


class OnnxEncoder(Encoder):
    """An ONNX φ(s, g) on an onnxruntime InferenceSession."""

    kind = "onnx"

    def __init__(self, name: str, path: str | Path, payload: bytes, sha256: str, device: str = "cpu"):
        path = Path(path)
        model = parse(payload, path)
        inputs = {i.name: i for i in model.graph.input}
        image = layout.pair_layout({n: input_layout(inputs[n], path) for n in INPUT_NAMES}, str(path))
        widths = set() if image else {_width(inputs[n]) for n in INPUT_NAMES} - {None}
        if len(widths) > 1:
            raise ProbeError(f"{path}: the ONNX model's inputs s and g have different widths {sorted(widths)}")
        out = model.graph.output[0]
        if _rank(out) not in (None, 2):
            raise ProbeError(f"{path}: the ONNX model's output {out.name} has rank {_rank(out)}; expected [N, d]")
        super().__init__(name, next(iter(widths), None), _width(out), file_provenance("onnx", path, sha256))
        self.image = image
        self.session = _session(payload, path, device)
        self.device = device

    def forward(self, s: np.ndarray, g: np.ndarray, device: str) -> np.ndarray:
        """One batch (:meth:`as_batch`'d) through the session (its first output); the first call embeds one pair
        first (:meth:`probe_one`)."""
        if not getattr(self, "_probed", False) and len(s):
            self.probe_one(s[:1], g[:1])
        return self._run(s, g)

    def probe_one(self, s: np.ndarray, g: np.ndarray) -> None:
        """Embed one pair under :data:`PROBE_SECONDS` (onnxruntime's terminate flag, set from a timer) and check
        that the output is one row no wider than :data:`MAX_OUT_WIDTH`; ProbeError otherwise."""
        # onnx/onnxruntime (optional, heavy) only for an .onnx encoder: encoders.load imports every encoder kind
        import onnxruntime as ort

        options = ort.RunOptions()
        options.log_severity_level = QUIET
        timer = threading.Timer(PROBE_SECONDS, lambda: setattr(options, "terminate", True))
        timer.start()
        try:
            out = self._run(s, g, options)
        except ProbeError:
            if options.terminate:
                raise ProbeError(f"{self.describe()} did not embed one pair within {PROBE_SECONDS:g} s (a loop "
                                 "without end?); refused") from None
            raise
        finally:
            timer.cancel()
        out = np.asarray(out)
        if out.ndim == 2 and out.shape[1] > MAX_OUT_WIDTH:
            raise ProbeError(f"{self.describe()} returns embeddings of width {out.shape[1]}, more than the "
                             f"{MAX_OUT_WIDTH} probe embeds; refused")
        self._probed = True

    def _run(self, s: np.ndarray, g: np.ndarray, options=None) -> np.ndarray:
        try:
            return self.session.run(None, {"s": self.as_batch(s), "g": self.as_batch(g)}, options)[0]
        except ProbeError:
            raise
        except Exception as exc:  # onnxruntime raises its own types for shape and type errors
            first = str(exc).splitlines()[0][:200] if str(exc) else type(exc).__name__
            raise ProbeError(f"{self.describe()} failed on a batch of {len(s)} pairs {layout.pair_shape(s)}: "
                             f"{first}") from None


def _session(payload: bytes, path: Path, device: str):
    """An InferenceSession of the model bytes: CUDA first when asked for and present, else CPU."""
    # onnx/onnxruntime (optional, heavy) only for an .onnx encoder: encoders.load imports every encoder kind
    import onnxruntime as ort

    providers = ["CPUExecutionProvider"]
    if device.startswith("cuda") and "CUDAExecutionProvider" in ort.get_available_providers():
        providers.insert(0, "CUDAExecutionProvider")
    options = ort.SessionOptions()
    options.log_severity_level = QUIET  # probe reports a failure in one line of its own
    try:
        return ort.InferenceSession(payload, sess_options=options, providers=providers)
    except Exception as exc:  # an invalid graph: onnxruntime's own exception types
        first = str(exc).splitlines()[0][:200] if str(exc) else type(exc).__name__
        raise ProbeError(f"{path}: onnxruntime cannot load the model: {first}") from None
