"""models.impala against OGBench's own flax ImpalaEncoder, without JAX.

``tests/data/impala_ogbench_reference.npz`` was written by running OGBench's ``impls/utils/encoders.py``
(flax 0.12.8, jax 0.10.2, CPU) on fixed random uint8 frames, with parameters made by :func:`reference_params`
below from each case's seed (in the flattened flax tree's path order): Xavier-uniform kernels as OGBench
initialises them, and non-zero biases and LayerNorm scales/offsets, so that a bias or LayerNorm mapped to the
wrong place shows. Per case it holds the configuration, the flax parameter paths, the parameter count and the
output; the frames are stored once per image shape. The cases are the four ``encoder_modules`` variants plus a
layer-norm, two-layer-MLP configuration and a 33×47×6 one (odd sizes exercise flax's "SAME" max-pool padding;
six channels are HIQL's φ([s; g])). Exact-erf GELU, torch's symmetric max-pool padding or torch's LayerNorm
epsilon each miss these outputs by 1e-4 or more; the port matches within 4e-6.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch
from torch import nn

from models.impala import (
    IMPALA_VARIANTS,
    ImpalaConfig,
    ImpalaEncoder,
    build_impala,
    flax_param_names,
    load_flax_params,
    max_pool_same,
)

REFERENCE = Path(__file__).parent / "data" / "impala_ogbench_reference.npz"
TOLERANCE = 1e-5  # float32: flax and torch sum the convolutions in different orders
# Parameter counts of OGBench's flax modules on 64×64×3 frames (the reference run's flattened params).
OGBENCH_PARAM_COUNTS = {
    "impala": 1_146_688,
    "impala_debug": 525_652,
    "impala_small": 1_105_056,
    "impala_large": 9_941_248,
}
OUT_DIMS = {"impala": 512, "impala_debug": 512, "impala_small": 512, "impala_large": 1024}


def reference_params(shapes: dict[str, tuple[int, ...]], seed: int) -> dict[str, np.ndarray]:
    """The reference run's parameters: drawn in sorted path order from ``default_rng(seed)``."""
    rng = np.random.default_rng(seed)
    out = {}
    for path in sorted(shapes):
        shape = tuple(shapes[path])
        if path.endswith("kernel"):
            fan_in = math.prod(shape[:-1])
            fan_out = math.prod(shape[:-2]) * shape[-1]
            bound = math.sqrt(6.0 / (fan_in + fan_out))
            out[path] = rng.uniform(-bound, bound, size=shape).astype(np.float32)
        elif path.endswith("scale"):
            out[path] = (1.0 + rng.uniform(-0.1, 0.1, size=shape)).astype(np.float32)
        else:
            out[path] = rng.uniform(-0.1, 0.1, size=shape).astype(np.float32)
    return out


@pytest.fixture(scope="module")
def reference():
    """The committed flax reference (small: outputs, frames, seeds)."""
    with np.load(REFERENCE) as z:
        return {k: z[k] for k in z.files}


def _cases() -> list[str]:
    with np.load(REFERENCE) as z:
        return sorted({k.split("/")[0] for k in z.files if not k.startswith("images/")})


def _reference_encoder(reference, case: str) -> tuple[ImpalaEncoder, torch.Tensor]:
    cfg = json.loads(str(reference[f"{case}/config"]))
    shape, images, seed = tuple(cfg.pop("image_shape")), cfg.pop("images"), cfg.pop("seed")
    enc = ImpalaEncoder(ImpalaConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in cfg.items()}), shape)
    names = flax_param_names(enc)
    assert sorted(names) == list(reference[f"{case}/param_names"]), "the flax tree's paths differ from the mapping"
    load_flax_params(enc, reference_params({path: shape for path, (_, shape) in names.items()}, seed))
    return enc.eval(), torch.from_numpy(reference[f"images/{images}"])


def test_reference_covers_every_variant():
    assert set(IMPALA_VARIANTS) <= set(_cases())


@pytest.mark.parametrize("case", _cases())
def test_outputs_equal_ogbench_flax(reference, case):
    enc, x = _reference_encoder(reference, case)
    with torch.no_grad():
        y = enc(x)
    ref = reference[f"{case}/output"]
    assert y.dtype == torch.float32 and tuple(y.shape) == ref.shape
    assert np.abs(y.numpy() - ref).max() < TOLERANCE
    assert sum(p.numel() for p in enc.parameters()) == int(reference[f"{case}/param_count"])


@pytest.mark.parametrize("name", sorted(OGBENCH_PARAM_COUNTS))
def test_parameter_counts_and_output_dims(name):
    enc = build_impala(name)
    assert sum(p.numel() for p in enc.parameters()) == OGBENCH_PARAM_COUNTS[name]
    assert enc.out_dim == OUT_DIMS[name]


def test_variants_are_ogbenchs():
    assert IMPALA_VARIANTS["impala"] == ImpalaConfig(1, (16, 32, 32), 2, None, (512,), False)
    assert IMPALA_VARIANTS["impala_small"] == ImpalaConfig(num_blocks=1)
    assert IMPALA_VARIANTS["impala_debug"] == ImpalaConfig(num_blocks=1, stack_sizes=(4, 4))
    assert IMPALA_VARIANTS["impala_large"] == ImpalaConfig(stack_sizes=(64, 128, 128), mlp_hidden_dims=(1024,))
    with pytest.raises(ValueError, match="unknown Impala encoder"):
        build_impala("impala_tiny")


def test_initialisation_is_ogbenchs():
    enc = build_impala("impala_debug")
    for m in enc.modules():
        if isinstance(m, (nn.Conv2d, nn.Linear)):
            fan_in = m.weight[0].numel()
            fan_out = m.weight.shape[0] * m.weight[0, 0].numel()
            assert m.weight.abs().max() <= math.sqrt(6.0 / (fan_in + fan_out))
            assert torch.count_nonzero(m.bias) == 0


def test_same_max_pool_pads_at_the_end():
    # 4 → pad (0, 1) → windows [0:3], [2:5]: the last window sees element 3 and the -inf pad, not element 0
    x = torch.arange(16, dtype=torch.float32).reshape(1, 1, 4, 4)
    assert max_pool_same(x).flatten().tolist() == [10.0, 11.0, 14.0, 15.0]
    assert max_pool_same(-x).flatten().tolist() == [0.0, -2.0, -8.0, -10.0]


@pytest.mark.parametrize(
    "make, message",
    [
        (lambda: torch.zeros(2, 3, 64, 64, dtype=torch.uint8), "channel-first"),
        (lambda: torch.zeros(2, 32, 32, 3, dtype=torch.uint8), "got shape \\[2, 32, 32, 3\\]"),
        (lambda: torch.zeros(2, 64, 64, 4, dtype=torch.uint8), "got shape"),
        (lambda: torch.zeros(64, 64, 3, dtype=torch.uint8), "got shape \\[64, 64, 3\\]"),
        (lambda: torch.zeros(2, 64, 64, 3), "got dtype float32"),
        (lambda: np.zeros((2, 64, 64, 3), np.uint8), "takes a torch tensor"),
    ],
)
def test_bad_input_is_one_line(make, message):
    enc = build_impala("impala_debug")
    with pytest.raises(ValueError, match=message) as err:
        enc(make())
    assert "\n" not in str(err.value) and "uint8 [N, 64, 64, 3] (NHWC)" in str(err.value)


def test_bad_flax_tree_is_one_line():
    enc = build_impala("impala_debug")
    params = reference_params({p: s for p, (_, s) in flax_param_names(enc).items()}, 0)
    params["MLP_0/Dense_0/kernel"] = params["MLP_0/Dense_0/kernel"].T
    with pytest.raises(ValueError, match="MLP_0/Dense_0/kernel has shape") as err:
        load_flax_params(enc, params)
    assert "\n" not in str(err.value)
    del params["MLP_0/Dense_0/kernel"]
    with pytest.raises(ValueError, match="missing"):
        load_flax_params(enc, params)


def test_uint8_batch_converted_per_call():
    torch.manual_seed(0)
    enc = build_impala("impala_debug").eval()
    x = torch.randint(0, 256, (2, 3, 64, 64, 3), dtype=torch.uint8)
    before = x.clone()
    with torch.no_grad():
        y = enc(x)
        flat = enc(x.reshape(6, 64, 64, 3))
    assert y.dtype == torch.float32 and tuple(y.shape) == (2, 3, 512)
    assert torch.equal(x, before) and x.dtype == torch.uint8  # the caller's frames stay uint8, untouched
    assert torch.allclose(y.reshape(6, 512), flat, atol=1e-6)
    with torch.no_grad(), torch.autocast("cpu", dtype=torch.bfloat16):
        yb = enc(x)
    assert yb.dtype == torch.bfloat16 and torch.allclose(yb.float(), y, atol=0.1)


def test_trains_and_dropout_follows_train_mode():
    torch.manual_seed(0)
    enc = ImpalaEncoder(ImpalaConfig(num_blocks=1, stack_sizes=(4, 4), dropout_rate=0.5))
    x = torch.randint(0, 256, (4, 64, 64, 3), dtype=torch.uint8)
    enc(x).square().mean().backward()
    assert all(p.grad is not None and torch.isfinite(p.grad).all() for p in enc.parameters())
    enc.eval()
    with torch.no_grad():
        assert torch.equal(enc(x), enc(x))
    enc.train()
    with torch.no_grad():
        assert not torch.equal(enc(x), enc(x))
