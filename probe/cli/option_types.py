"""Argparse types with ranges: every numeric, seed and output-directory option is checked here, once.

Used by every command (probe/cli/commands/); a bad value is a one-line usage error, exit 2.
"""

from __future__ import annotations

import argparse
import math

from probe.config.limits import LIMITS, MAX_SEED  # noqa: F401  (re-exported for the commands)
from probe.core.errors import ProbeError
from probe.core.io import check_writable_dir

MAX_COUNT = LIMITS["count"].high  # a step, batch or episode count beyond this is a typo


class OneLineParser(argparse.ArgumentParser):
    """An ArgumentParser whose usage errors are one line on stderr (exit 2), like ProbeError's."""

    def error(self, message: str):
        """Print ``<prog>: error: <message>`` as one line and exit 2 (no usage block)."""
        self.exit(2, f"{self.prog}: error: {' '.join(message.split())}\n")


def _number(text: str, kind):
    what = "an integer" if kind is int else "a number"
    try:
        value = kind(text)
    except (TypeError, ValueError):
        raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
    if kind is float and not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
    return value


def int_at_least(minimum: int, maximum: int = MAX_COUNT, why: str = ""):
    """An argparse type: an integer in [minimum, maximum] (``why``: the reason for the cap, shown above it)."""
    def parse(text: str) -> int:
        value = _number(text, int)
        if not minimum <= value <= maximum:
            reason = f" ({why})" if why and value > maximum else ""
            raise argparse.ArgumentTypeError(f"expected an integer in [{minimum}, {maximum}]{reason}, got {value}")
        return value

    parse.__name__ = f"integer >= {minimum}"
    return parse


def float_in(minimum: float, maximum: float = math.inf, why: str = ""):
    """An argparse type: a finite number in [minimum, maximum]; ``minimum`` 0 or the table's smallest
    positive value (below it: "expected a number > 0" when the number is not positive)."""
    def parse(text: str) -> float:
        value = _number(text, float)
        if minimum > 0 and not value > 0:
            raise argparse.ArgumentTypeError(f"expected a number > 0, got {value}")
        if not value >= minimum and minimum == 0:
            raise argparse.ArgumentTypeError(f"expected a number >= 0, got {value}")
        if not minimum <= value <= maximum:
            reason = f" ({why})" if why else ""
            raise argparse.ArgumentTypeError(f"expected a number in [{minimum:g}, {maximum:g}]{reason}, got {value}")
        return value

    parse.__name__ = f"number >= {minimum}"
    return parse


def capped(quantity: str):
    """The argparse type of one quantity of :data:`probe.config.limits.LIMITS` (its range and reason)."""
    limit = LIMITS[quantity]
    if limit.kind is int:
        return int_at_least(limit.low, limit.high, limit.why)
    return float_in(limit.low, limit.high, limit.why)


positive_int = capped("count")
nonneg_int = int_at_least(0)
seed = capped("seed")
port = int_at_least(1, 65535)


def seed_list(text: str) -> list[int]:
    """An argparse type: comma-separated seeds or ranges ``a-b`` (both ends included), each in [0, MAX_SEED],
    at most LIMITS["seeds"] of them in all, none listed twice (as a sweep spec's ``seeds``)."""
    items = [x.strip() for x in text.split(",") if x.strip()]
    if not items:
        raise argparse.ArgumentTypeError(f"expected comma-separated seeds, got {text!r}")
    seeds: list[int] = []
    most = LIMITS["seeds"].high
    for item in items:
        if "-" in item.strip("-"):
            low, high = (seed(x) for x in item.split("-", 1))
            if high < low or len(seeds) + high - low >= most:
                raise argparse.ArgumentTypeError(f"expected a seed range low-high (at most {most:,} seeds in all), "
                                                 f"got {item!r}")
            seeds.extend(range(low, high + 1))
        else:
            seeds.append(seed(item))
        if len(seeds) > most:
            raise argparse.ArgumentTypeError(f"expected at most {most:,} seeds, got more in {text!r}")
    seen: set[int] = set()
    for s in seeds:
        if s in seen:  # a spec's seeds refuse it too (probe.experiments.sweep_spec.parse_seeds)
            raise argparse.ArgumentTypeError(f"seed {s} is listed twice in {text!r}")
        seen.add(s)
    return seeds


def int_list(text: str) -> list[int]:
    """An argparse type: comma-separated non-negative integers (task ids)."""
    items = [x.strip() for x in text.split(",") if x.strip()]
    if not items:
        raise argparse.ArgumentTypeError(f"expected comma-separated integers, got {text!r}")
    return [nonneg_int(x) for x in items]


def name_list(what: str):
    """An argparse type: comma-separated names (methods, agents), kept as the text; refused when it names none,
    so ``""`` is refused as ``",,,"`` is rather than meaning the default."""
    def parse(text: str) -> str:
        if not any(x.strip() for x in text.split(",")):
            raise argparse.ArgumentTypeError(f"expected comma-separated {what} names, got {text!r}")
        return text

    parse.__name__ = f"{what} list"
    return parse


def positive_float(text: str) -> float:
    """An argparse type: a finite number > 0."""
    value = _number(text, float)
    if not value > 0:
        raise argparse.ArgumentTypeError(f"expected a number > 0, got {value}")
    return value


def nonneg_float(text: str) -> float:
    """An argparse type: a finite number >= 0."""
    value = _number(text, float)
    if not value >= 0:
        raise argparse.ArgumentTypeError(f"expected a number >= 0, got {value}")
    return value


_bin_count = capped("bin")


def bin_size(text: str) -> str:
    """An argparse type for ``--bin``: ``auto`` or an integer in LIMITS["bin"]'s range (kept as text)."""
    if text.strip() == "auto":
        return "auto"
    return str(_bin_count(text))



EMPTY_PATH = "an empty path ({!r}) would mean the current directory; give the directory, '.' for this one"


def named_path(text: str) -> str:
    """An argparse type for a path that must be named (an empty one would silently mean the current directory)."""
    if not text.strip():
        raise argparse.ArgumentTypeError(EMPTY_PATH.format(text))
    return text


def writable_dir(text: str) -> str:
    """An argparse type for output directories: one that is, or can be made, writable."""
    named_path(text)
    try:
        check_writable_dir(text, "directory")
    except ProbeError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return text


def device(text: str) -> str:
    """An argparse type for ``--device``: auto, cpu or cuda, resolved by :func:`probe.core.devices.resolve_device`
    (``auto`` becomes cuda or cpu; ``cuda`` without CUDA is a usage error)."""
    # not at import: probe --help imports this module, and the device check loads torch
    from probe.core.devices import resolve_device

    try:
        return resolve_device(text)
    except ProbeError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def encoder_spec(text: str) -> str:
    """An argparse type for ``--encoder``: ``NAME=PATH`` (the name's rules and the file are checked by the library,
    :func:`probe.analysis.encoders.load.parse_spec`)."""
    name, sep, path = text.partition("=")
    if not sep or not name or not path.strip():
        raise argparse.ArgumentTypeError(f"expected NAME=PATH, e.g. mine=phi.onnx, got {text!r}")
    return text


def add_encoder_option(p: argparse.ArgumentParser) -> None:
    """``--encoder NAME=PATH``, repeatable: an external encoder (ONNX, torch.export .pt2 or embeddings npz)."""
    p.add_argument("--encoder", action="append", default=None, metavar="NAME=PATH", type=encoder_spec,
                   help="an encoder of your own, probed like a method under NAME: an ONNX model or torch.export "
                        ".pt2 program of phi(s, g) (inputs s, g: float32 [N, obs_dim]; output [N, d]), or an npz "
                        "of embeddings of `probe inputs` (embeddings, inputs_sha256); repeatable")
    p.add_argument("--trust-code", action="append", default=None, metavar="PATH",
                   help="load the --encoder .pt2 at PATH although torch runs code from it while loading (its guards "
                        "and shape expressions are Python); without it a .pt2 is refused. Only for files you trust: "
                        "ONNX and embeddings files never run code; repeatable")


def encoders_of(args) -> list:
    """The :class:`probe.analysis.encoders.load.EncoderSpec` list of ``--encoder`` and ``--trust-code``."""
    # not at import: probe --help imports this module, and the encoder kinds load torch
    from probe.analysis.encoders.load import encoder_specs

    return encoder_specs(args.encoder, args.trust_code)


def add_projector_option(p: argparse.ArgumentParser) -> None:
    """``--projector DIR``: the embeddings and per-row metadata in TensorBoard projector format."""
    p.add_argument("--projector", default=None, metavar="DIR", type=writable_dir,
                   help="also write the embeddings and per-row metadata in TensorBoard projector format into DIR "
                        "(tensorboard --logdir DIR, then its Projector tab)")


def state_run(text: str) -> tuple[str, str]:
    """``--state-run [METHOD=]DIR``: (the visual method it pairs with, default carl; the run directory)."""
    method, sep, path = text.partition("=") if "=" in text else ("carl", "", text)
    if sep and (not method or not path):
        raise ValueError(text)
    return method, path


def state_runs_of(pairs: list[tuple[str, str]] | None) -> dict[str, str] | None:
    """The ``--state-run`` pairs as ``{method: run directory}`` (None without any); ProbeError when a method is
    paired twice."""
    if not pairs:
        return None
    paired = [m for m, _ in pairs]
    if len(set(paired)) != len(paired):
        raise ProbeError(f"--state-run pairs {max(paired, key=paired.count)!r} twice; give each method one state run")
    return dict(pairs)
