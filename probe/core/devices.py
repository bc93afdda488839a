"""The torch device of a command (``--device auto|cpu|cuda``) and what each device is set up with.

One resolver for every command that trains or embeds: ``auto`` is CUDA when torch sees a
CUDA device, else the CPU; ``cuda`` without one is a one-line error (exit 2), before
anything is loaded or written. On CUDA, fp32 matmuls use TF32 (:func:`prepare`), and
host-to-device copies of a batch's index arrays go through pinned memory without
waiting for the device (:func:`to_device`), so a training step never blocks the host.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from probe.core.errors import ProbeError

DEVICE_CHOICES = ("auto", "cpu", "cuda")


def cuda_available() -> bool:
    """Whether torch sees a usable CUDA device."""
    import torch

    return bool(torch.cuda.is_available())


def resolve_device(name: str) -> str:
    """``auto`` -> ``cuda`` when CUDA is present, else ``cpu``; ``cpu``/``cuda`` as given.

    ``cuda`` (or ``cuda:N``) without CUDA raises ProbeError; an unknown name too.
    """
    text = str(name).strip().lower()
    if text == "auto":
        return "cuda" if cuda_available() else "cpu"
    if text == "cpu":
        return "cpu"
    if text == "cuda" or (text.startswith("cuda:") and text[5:].isdigit()):
        if not cuda_available():
            import torch

            build = "" if torch.version.cuda else " (a CPU-only build)"
            raise ProbeError(f"no CUDA device is available to torch {torch.__version__}{build}; "
                             "use --device cpu or auto")
        return text
    raise ProbeError(f"unknown device {name!r}; choose one of {', '.join(DEVICE_CHOICES)}")


def prepare(device: str) -> None:
    """Per-device settings before a run: TF32 for fp32 matmuls and convolutions on CUDA (no-op on CPU)."""
    import torch

    if torch.device(device).type != "cuda":
        return
    matmul = torch.backends.cuda.matmul
    if hasattr(matmul, "fp32_precision"):  # the API of torch >= 2.9
        matmul.fp32_precision = "tf32"
        torch.backends.cudnn.conv.fp32_precision = "tf32"
    else:
        matmul.allow_tf32 = True
        torch.backends.cudnn.allow_tf32 = True


def to_device(array: np.ndarray, device):
    """A numpy array as a tensor on ``device``; on CUDA copied from pinned memory without a host sync.

    The pinned staging block comes from torch's caching host allocator, which keeps it until
    the copy has finished, so ``array`` may be reused at once.
    """
    import torch

    tensor = torch.from_numpy(np.ascontiguousarray(array))
    target = torch.device(device).type
    if target == "cpu":
        return tensor
    if target == "cuda":
        return tensor.pin_memory().to(device, non_blocking=True)
    return tensor.to(device)


SIMD_FLAGS = ("avx2", "fma", "avx512f", "avx512bw", "avx512vl", "avx512_vnni", "avx512_bf16", "amx_bf16", "amx_tile")


def cpu_flags() -> list[str]:
    """The SIMD flags of :data:`SIMD_FLAGS` this CPU has (``/proc/cpuinfo``; empty elsewhere): which kernels
    MKL, oneDNN and numpy pick depends on them, and with the kernels the last bits of a CPU run."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("flags"):
                have = set(line.split(":", 1)[1].split())
                return [f for f in SIMD_FLAGS if f in have]
    except OSError:
        pass
    return []


def cpu_model() -> str:
    """The CPU's model name (``/proc/cpuinfo`` on Linux, else :func:`platform.processor`) and its core count.

    Recorded with every finished trial: a dataset generated on another CPU differs bit-for-bit,
    and so do CPU training runs, so a study's report says which machines its trials ran on."""
    import platform

    name = ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                name = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{name or platform.processor() or platform.machine()}, {os.cpu_count()} cores"
