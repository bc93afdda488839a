"""Source 4: a ``torch.export`` program (``.pt2``), loaded with ``torch.export.load``; never a pickled module.

A ``.pt2`` is a program, and torch runs parts of it as Python while loading it: it ``exec``'s the
guards of ``models/model.json`` when ``program.module()`` is built, parses every symbolic shape
with ``sympy.sympify`` (which evaluates a string), unpickles weights saved with ``use_pickle``,
and can load AOTInductor shared libraries. No check of some of its fields makes that safe, so
:func:`probe.analysis.encoders.load.load_encoder` refuses a ``.pt2`` unless the user passes
``--trust-code`` for that file; this module is reached only then (or for the file ``probe
export`` has just written).

What runs then is a sanity check of the layout, which catches a wrong or damaged file early and
is no defence against a hostile one (:func:`check_archive`): one root folder holding only the
members ``torch.export.save`` writes for one program, no member name with a NUL byte or used
twice, no weight or constant stored as a pickle, sample inputs that ``torch.load(weights_only=True)``
takes, node targets that are operators and symbolic shapes made of sizes. ``torch.export.load``
then runs with ``TORCH_FORCE_WEIGHTS_ONLY_LOAD=1``, and the loaded graph's call targets are checked
again.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import pickle
import re
import zipfile
from pathlib import Path

import numpy as np

from probe.analysis.encoders import layout
from probe.analysis.encoders.base import Encoder, file_provenance
from probe.core.errors import ProbeError
from probe.core.zips import check_member_names

FIXED_MEMBERS = {"archive_format", "archive_version", "byteorder", ".data/version", ".data/serialization_id",
                 "models/model.json", "data/weights/model_weights_config.json",
                 "data/constants/model_constants_config.json", "data/sample_inputs/model.pt"}
RAW_MEMBERS = re.compile(r"^data/(weights/weight_|constants/tensor_)\d+$")
# torch.ops.<namespace>.<op>[.<overload>]; private ops (aten._to_copy, aten._native_batch_norm_legit_no_training:
# a CNN's uint8 -> float and eval-mode batch norm) are operators too, a dunder attribute never is
OP_TARGET = re.compile(r"^torch\.ops(\.(?!__)[A-Za-z0-9_]+){2,3}$")
OPERATOR_TARGETS = {f"_operator.{n}" for n in ("add", "sub", "mul", "truediv", "floordiv", "mod", "pow", "neg",
                                                "pos", "abs", "getitem", "eq", "ne", "lt", "le", "gt", "ge",
                                                "and_", "or_", "not_", "invert")} | \
                   {f"math.{n}" for n in ("sqrt", "floor", "ceil", "trunc", "exp", "log")}
EXPRESSION_WORDS = {"Symbol", "Integer", "Rational", "Float", "Add", "Mul", "Pow", "Max", "Min", "Abs", "Mod",
                    "FloorDiv", "CeilToInt", "FloorToInt", "PythonMod", "ModularIndexing", "Where", "CleanDiv",
                    "IntTrueDiv", "FloatTrueDiv", "TruncToInt", "Eq", "Ne", "Lt", "Le", "Gt", "Ge", "And", "Or",
                    "Not", "True", "False", "positive", "integer", "nonnegative", "real", "finite", "oo"}
EXPRESSION_TOKEN = re.compile(r"\s*(?:(?P<word>[A-Za-z_][A-Za-z0-9_]*)|'(?P<quoted>[a-z]{1,4}\d+)'|"
                              r"(?P<number>\d+(?:\.\d+)?(?:e[-+]?\d+)?)|(?P<op>\*\*|//|[-+*/%(),=<>!]=?))")
SYMBOL_NAME = re.compile(r"^[a-z]{1,4}\d+$")


def safe_expression(text: str) -> bool:
    """Whether a symbolic-shape string holds only symbol names, numbers, operators and :data:`EXPRESSION_WORDS`
    (what ``sympy.sympify`` can then evaluate without reaching any other Python)."""
    pos = 0
    while pos < len(text):
        m = EXPRESSION_TOKEN.match(text, pos)
        if not m or m.end() == pos:
            return text[pos:].strip() == ""
        word = m.group("word")
        if word is not None and word not in EXPRESSION_WORDS and not SYMBOL_NAME.fullmatch(word):
            return False
        pos = m.end()
    return True


def _walk(obj, refuse) -> None:
    """Call ``refuse(key, value)`` for every ``target`` and ``expr_str`` string in a json tree."""
    stack = [obj]
    while stack:
        x = stack.pop()
        if isinstance(x, dict):
            for key, value in x.items():
                if key in ("target", "expr_str") and isinstance(value, str):
                    refuse(key, value)
                elif isinstance(value, (dict, list)):
                    stack.append(value)
        elif isinstance(x, list):
            stack.extend(v for v in x if isinstance(v, (dict, list)))


def _check_program(path: Path, text: bytes) -> None:
    """ProbeError for a node target that is not an operator or an expression that is not a plain shape."""
    try:
        program = json.loads(text)
    except ValueError:
        raise ProbeError(f"{path}: its models/model.json is not JSON: not a torch.export program") from None

    def refuse(key: str, value: str) -> None:
        if key == "target" and not (OP_TARGET.fullmatch(value) or value in OPERATOR_TARGETS):
            raise ProbeError(f"{path}: the program calls {value[:80]!r}, which is not a torch operator; probe "
                             "loads torch.export programs of operators only (nothing of a user's Python runs)")
        if key == "expr_str" and not safe_expression(value):
            raise ProbeError(f"{path}: the program holds a symbolic shape {value[:80]!r} that is not an "
                             "expression of sizes (refused: sympy would evaluate it as Python)")

    _walk(program, refuse)


def _check_payloads(path: Path, z: zipfile.ZipFile, root: str) -> None:
    """No weight or constant with ``use_pickle`` (or an object constant); sample inputs the safe unpickler takes."""
    # torch (~0.7 s) only for a .pt2 encoder: encoders.load imports every encoder kind
    import torch

    for member in ("data/weights/model_weights_config.json", "data/constants/model_constants_config.json"):
        try:
            config = json.loads(z.read(root + member)).get("config", {})
        except (ValueError, AttributeError):
            raise ProbeError(f"{path}: its {member} is not a JSON payload config: not a torch.export program") \
                from None
        for fqn, meta in (config.items() if isinstance(config, dict) else []):
            if not isinstance(meta, dict) or meta.get("use_pickle") is not False or \
                    not RAW_MEMBERS.fullmatch("data/" + member.split("/")[1] + "/" + str(meta.get("path_name"))):
                raise ProbeError(f"{path}: {fqn!r} in {member} is stored as a pickle or an object, which probe "
                                 "never loads (save plain tensors with torch.export.save)")
    try:
        torch.load(io.BytesIO(z.read(root + "data/sample_inputs/model.pt")), weights_only=True)
    except (pickle.UnpicklingError, RuntimeError, ValueError, EOFError, zipfile.BadZipFile) as exc:
        first = str(exc).splitlines()[0][:120] if str(exc) else type(exc).__name__
        raise ProbeError(f"{path}: its sample inputs are not plain tensors (the safe unpickler refuses them: "
                         f"{first}); probe never runs a pickle") from None


def check_archive(path: Path, handle) -> None:
    """The checks of the module docstring on an open ``.pt2`` file; ProbeError naming the first problem."""
    try:
        with zipfile.ZipFile(handle) as z:
            names = check_member_names(path, z)
            roots = {n.split("/", 1)[0] for n in names}
            if len(roots) != 1 or any("/" not in n for n in names):
                raise ProbeError(f"{path}: not a torch.export archive (its members are not in one root folder)")
            root = next(iter(roots)) + "/"
            inner = [n[len(root):] for n in names]
            extra = [n for n in inner
                     if n not in FIXED_MEMBERS and not RAW_MEMBERS.fullmatch(n) and not n.endswith("/")]
            if extra:
                raise ProbeError(f"{path}: the archive holds {extra[0]!r}, which is not part of a plain torch.export "
                                 "program (AOTInductor code, extra files, pickled objects or another model are "
                                 "refused)")
            missing = sorted(FIXED_MEMBERS - {".data/serialization_id", "byteorder"} - set(inner))
            if missing:
                raise ProbeError(f"{path}: not a torch.export program (no {missing[0]})")
            if z.read(root + "archive_format").strip() != b"pt2":
                raise ProbeError(f"{path}: not a torch.export program (archive_format is not pt2)")
            _check_program(path, z.read(root + "models/model.json"))
            _check_payloads(path, z, root)
    except (zipfile.BadZipFile, OSError, KeyError, EOFError) as exc:
        raise ProbeError(f"{path}: not a readable .pt2 archive ({type(exc).__name__})") from None


@contextlib.contextmanager
def _weights_only():
    """``TORCH_FORCE_WEIGHTS_ONLY_LOAD=1`` for the block: every torch.load in it uses the safe unpickler."""
    old = os.environ.get("TORCH_FORCE_WEIGHTS_ONLY_LOAD")
    os.environ["TORCH_FORCE_WEIGHTS_ONLY_LOAD"] = "1"
    try:
        yield
    finally:
        if old is None:
            os.environ.pop("TORCH_FORCE_WEIGHTS_ONLY_LOAD", None)
        else:
            os.environ["TORCH_FORCE_WEIGHTS_ONLY_LOAD"] = old


def _check_graph(path: Path, program) -> None:
    """Every call in the loaded graph is an operator (OpOverload, packet, higher-order op) or an allowed function."""
    # torch (~0.7 s) only for a .pt2 encoder: encoders.load imports every encoder kind
    import torch

    allowed = (torch._ops.OpOverload, torch._ops.OpOverloadPacket, torch._ops.HigherOrderOperator)
    for node in program.graph.nodes:
        if node.op == "call_function" and not isinstance(node.target, allowed):
            name = f"{getattr(node.target, '__module__', '')}.{getattr(node.target, '__name__', node.target)}"
            if name not in OPERATOR_TARGETS:
                raise ProbeError(f"{path}: the program calls {name!r}, which is not a torch operator")
        elif node.op in ("call_module", "call_method"):
            raise ProbeError(f"{path}: the program has a {node.op} node; probe loads graphs of operators only")


def _input_layout(path: Path, program, names: set[str]) -> tuple[bool, set[int]]:
    """(image, state widths) of the program's user inputs ``names``, by each placeholder's example value (its dtype
    and shape, :func:`probe.analysis.encoders.layout.classify`); ProbeError for another layout or two widths."""
    layouts, widths = {}, set()
    for node in program.graph.nodes:
        if node.op == "placeholder" and node.name in names:
            val = node.meta.get("val")
            shape = getattr(val, "shape", None)
            dims = None if shape is None else [d if isinstance(d, int) else None for d in shape]
            dtype = getattr(val, "dtype", None)
            try:
                np_dtype = None if dtype is None else np.dtype(str(dtype).removeprefix("torch."))
            except TypeError:  # bfloat16 and the like: not uint8, so not an image input
                np_dtype = np.float32
            layouts[node.name] = layout.classify(np_dtype, dims, f"{path}: the program's input {node.name}")
            if dims is not None and len(dims) == 2 and dims[1] is not None:
                widths.add(int(dims[1]))
    image = layout.pair_layout(layouts, str(path)) if layouts else False
    if len(widths) > 1:
        raise ProbeError(f"{path}: the program's inputs have different widths {sorted(widths)}")
    return image, widths


class Pt2Encoder(Encoder):
    """A ``torch.export`` program of φ(s, g): two inputs (s, g), one [N, d] output."""

    kind = "pt2"

    def __init__(self, name: str, path: str | Path, payload: bytes, sha256: str, device: str = "cpu"):
        # torch (~0.7 s) only for a .pt2 encoder: encoders.load imports every encoder kind
        import torch

        path = Path(path)
        check_archive(path, io.BytesIO(payload))
        try:
            with _weights_only():
                program = torch.export.load(io.BytesIO(payload))
        except Exception as exc:  # torch raises many types for a malformed program
            first = str(exc).splitlines()[0][:160] if str(exc) else type(exc).__name__
            raise ProbeError(f"{path}: torch.export.load refuses it ({type(exc).__name__}: {first})") from None
        _check_graph(path, program)
        specs = [s for s in program.graph_signature.input_specs if s.kind.name == "USER_INPUT"]
        if len(specs) != 2:
            raise ProbeError(f"{path}: the program takes {len(specs)} inputs; probe feeds two, s and g")
        image, widths = _input_layout(path, program, {s.arg.name for s in specs})
        super().__init__(name, next(iter(widths), None), None, file_provenance("pt2", path, sha256))
        self.image = image
        self.module = program.module()

    def forward(self, s: np.ndarray, g: np.ndarray, device: str) -> np.ndarray:
        """One batch (:meth:`as_batch`'d: uint8 images or float32 states) through the program, on the CPU."""
        # torch (~0.7 s) only for a .pt2 encoder: encoders.load imports every encoder kind
        import torch

        try:
            with torch.no_grad():
                out = self.module(torch.from_numpy(self.as_batch(s)), torch.from_numpy(self.as_batch(g)))
        except ProbeError:
            raise
        except Exception as exc:  # a guard on the input shapes, or the program's own failure
            first = str(exc).splitlines()[0][:200] if str(exc) else type(exc).__name__
            raise ProbeError(f"{self.describe()} failed on a batch of {len(s)} pairs {layout.pair_shape(s)}: "
                             f"{first}") from None
        if isinstance(out, (tuple, list)):
            out = out[0] if len(out) else None
        if not isinstance(out, torch.Tensor):
            raise ProbeError(f"{self.describe()} returned {type(out).__name__}, not a tensor [N, d]")
        return out.detach().float().cpu().numpy()
