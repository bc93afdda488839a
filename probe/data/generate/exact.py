"""The generators' norms, in arithmetic that rounds the same on every IEEE-754 CPU.

``np.linalg.norm`` of a 1-D vector is BLAS ``ddot``, whose OpenBLAS kernel is chosen per CPU at
load time: the SkylakeX kernel of AVX-512 CPUs fuses the multiply-add, the Haswell kernel does
not, and the two differ by one ulp on 16 % of random 2-vectors (studies/README.md, "Machines and
datasets"). Python float ``*``, ``+``, ``/`` and ``math.sqrt`` are correctly rounded after each
operation on every IEEE machine, and give the Haswell kernel's ``x*x + y*y`` exactly.
"""

from __future__ import annotations

import math

import numpy as np


def norm2(x: float, y: float) -> float:
    """``sqrt(x*x + y*y)``, each operation rounded on its own (no fused multiply-add, no BLAS)."""
    x, y = float(x), float(y)
    return math.sqrt(x * x + y * y)


def unit_direction(frm, to) -> np.ndarray:
    """``(to - frm) / (|to - frm| + 1e-6)`` as OGBench's oracle computes it, in Python floats."""
    dx, dy = float(to[0]) - float(frm[0]), float(to[1]) - float(frm[1])
    n = norm2(dx, dy) + 1e-6
    return np.array([dx / n, dy / n])
