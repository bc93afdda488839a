"""OGBench's Impala encoder family in PyTorch (the visual trunk of OGBench's pixel agents).

A line-for-line port of ``impls/utils/encoders.py`` of OGBench (seohongpark/ogbench, commit 1d41409), with the
MLP head of ``impls/utils/networks.py``. Cited below as ``encoders.py:L`` and ``networks.py:L``.

Layout, as OGBench's flax modules compute it:

- input uint8 ``[..., H, W, C]`` (NHWC, OGBench's 64×64×3 frames; HIQL's φ([s; g]) stacks s and g on the channel
  axis, so C = 6 there), cast to float32 and divided by 255 inside ``forward``, one batch at a time
  (``encoders.py:84``);
- per stack of ``stack_sizes`` (times ``width``): 3×3 conv, 3×3/2 max-pool with flax's "SAME" padding, then
  ``num_blocks`` residual blocks ``x + conv(relu(conv(relu(x))))`` (``ResnetStack``, ``encoders.py:10-57``);
  optional dropout after each stack (``encoders.py:90-91``);
- ReLU, optional LayerNorm over channels, flatten in H, W, C order (``encoders.py:93-96``);
- OGBench's MLP with ``activate_final=True``: Dense → GELU (tanh form, flax's ``nn.gelu`` default) → optional
  LayerNorm per entry of ``mlp_hidden_dims`` (``encoders.py:98``, ``networks.py:35-60``).

The output is ``[..., mlp_hidden_dims[-1]]`` float32 (512 for ``impala``/``impala_small``/``impala_debug``, 1024 for
``impala_large``). Initialisers follow OGBench: conv kernels Xavier-uniform (``encoders.py:19``), dense kernels
variance-scaling(1, fan_avg, uniform), which is Xavier-uniform too (``networks.py:10-12``), biases zero, LayerNorm
scale one and bias zero with flax's epsilon 1e-6. :func:`load_flax_params` reads a flax parameter tree of
OGBench's ``ImpalaEncoder`` into a module built here (kernels transposed: Dense [in, out] → Linear [out, in],
Conv HWIO → OIHW).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

LAYER_NORM_EPS = 1e-6  # flax.linen.LayerNorm's default epsilon (torch's is 1e-5)
IMAGE_SHAPE = (64, 64, 3)  # OGBench's visual frames, [H, W, C]


@dataclass(frozen=True)
class ImpalaConfig:
    """The fields of OGBench's ``ImpalaEncoder`` (``encoders.py:60-68``), with its defaults."""

    width: int = 1
    stack_sizes: tuple[int, ...] = (16, 32, 32)
    num_blocks: int = 2
    dropout_rate: float | None = None
    mlp_hidden_dims: tuple[int, ...] = (512,)
    layer_norm: bool = False


# OGBench's ``encoder_modules`` (encoders.py:139-144). None sets layer_norm or dropout_rate, and OGBench's agents
# build them with no arguments (e.g. hiql.py ``encoder_module()``), so the visual agents' encoders have neither.
IMPALA_VARIANTS: dict[str, ImpalaConfig] = {
    "impala": ImpalaConfig(),
    "impala_debug": ImpalaConfig(num_blocks=1, stack_sizes=(4, 4)),
    "impala_small": ImpalaConfig(num_blocks=1),
    "impala_large": ImpalaConfig(stack_sizes=(64, 128, 128), mlp_hidden_dims=(1024,)),
}


def _same_pads(size: int, window: int, stride: int) -> tuple[int, int]:
    """flax/lax "SAME" padding of one spatial axis: (low, high), the extra element on the high side."""
    out = math.ceil(size / stride)
    total = max((out - 1) * stride + window - size, 0)
    return total // 2, total - total // 2


def max_pool_same(x: torch.Tensor, window: int = 3, stride: int = 2) -> torch.Tensor:
    """``nn.max_pool(x, (3, 3), strides=(2, 2), padding='SAME')`` of flax on an NCHW tensor (``encoders.py:29-34``).

    flax pads with -inf and puts the odd element of the padding at the end (64 → pad (0, 1) → 32), which torch's
    symmetric ``MaxPool2d(padding=1)`` does not reproduce; so the padding is explicit here.
    """
    (top, bottom), (left, right) = (_same_pads(x.shape[-2], window, stride), _same_pads(x.shape[-1], window, stride))
    if top or bottom or left or right:
        x = F.pad(x, (left, right, top, bottom), value=float("-inf"))
    return F.max_pool2d(x, kernel_size=window, stride=stride)


def _conv3x3(in_ch: int, out_ch: int) -> nn.Conv2d:
    """``nn.Conv(features, (3, 3), strides=1, padding='SAME', kernel_init=xavier_uniform())`` (``encoders.py:20-26``).

    "SAME" with a 3×3 kernel at stride 1 pads one on each side; flax's conv bias starts at zero.
    """
    conv = nn.Conv2d(in_ch, out_ch, kernel_size=3, stride=1, padding=1)
    nn.init.xavier_uniform_(conv.weight)
    nn.init.zeros_(conv.bias)
    return conv


class ResidualBlock(nn.Module):
    """One block of ``ResnetStack``: ``x + conv(relu(conv(relu(x))))`` (``encoders.py:36-55``)."""

    def __init__(self, channels: int):
        super().__init__()
        self.conv0 = _conv3x3(channels, channels)
        self.conv1 = _conv3x3(channels, channels)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """The block on an NCHW tensor; the shape is kept."""
        return x + self.conv1(F.relu(self.conv0(F.relu(x))))


class ResnetStack(nn.Module):
    """OGBench's ``ResnetStack`` (``encoders.py:10-57``): conv, optional SAME max-pool, residual blocks."""

    def __init__(self, in_ch: int, num_features: int, num_blocks: int, max_pooling: bool = True):
        super().__init__()
        self.conv = _conv3x3(in_ch, num_features)
        self.max_pooling = max_pooling
        self.blocks = nn.ModuleList([ResidualBlock(num_features) for _ in range(num_blocks)])

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """The stack on an NCHW tensor: [N, in_ch, H, W] → [N, num_features, ceil(H/2), ceil(W/2)]."""
        x = self.conv(x)
        if self.max_pooling:
            x = max_pool_same(x)
        for block in self.blocks:
            x = block(x)
        return x


def _dense(in_dim: int, out_dim: int) -> nn.Linear:
    """``nn.Dense(size, kernel_init=default_init())``: variance-scaling(1, fan_avg, uniform), zero bias
    (``networks.py:10-12, 55``)."""
    lin = nn.Linear(in_dim, out_dim)
    nn.init.xavier_uniform_(lin.weight)
    nn.init.zeros_(lin.bias)
    return lin


class ImpalaEncoder(nn.Module):
    """OGBench's ``ImpalaEncoder`` (``encoders.py:60-100``) on uint8 NHWC frames.

    ``forward`` takes uint8 ``[..., H, W, C]`` with ``(H, W, C) == image_shape`` and at least one leading axis, and
    returns float32 ``[..., out_dim]`` (the autocast dtype inside an autocast region). Bad input raises a one-line
    ``ValueError``.
    """

    def __init__(self, config: ImpalaConfig = ImpalaConfig(), image_shape: tuple[int, int, int] = IMAGE_SHAPE):
        super().__init__()
        if len(image_shape) != 3 or min(image_shape) < 1:
            raise ValueError(f"image_shape must be (H, W, C) with positive sizes, got {tuple(image_shape)}")
        if not config.stack_sizes or not config.mlp_hidden_dims:
            raise ValueError("an Impala encoder needs at least one stack and one MLP layer")
        self.config = config
        self.image_shape = tuple(int(s) for s in image_shape)
        h, w, ch = self.image_shape
        stacks = []
        for size in config.stack_sizes:
            stacks.append(ResnetStack(ch, size * config.width, config.num_blocks))
            ch = size * config.width
            h, w = math.ceil(h / 2), math.ceil(w / 2)
        self.stacks = nn.ModuleList(stacks)
        # flax's nn.Dropout is applied with deterministic=not train, and OGBench's agents never pass train=False
        # (train defaults to True, encoders.py:83); here it follows module.train()/eval() as torch's does.
        self.dropout = nn.Dropout(config.dropout_rate) if config.dropout_rate is not None else None
        self.conv_norm = nn.LayerNorm(ch, eps=LAYER_NORM_EPS) if config.layer_norm else None
        self.flat_dim = h * w * ch
        mlp: list[nn.Module] = []
        d = self.flat_dim
        for size in config.mlp_hidden_dims:
            mlp += [_dense(d, size), nn.GELU(approximate="tanh")]
            if config.layer_norm:
                mlp.append(nn.LayerNorm(size, eps=LAYER_NORM_EPS))
            d = size
        self.mlp = nn.Sequential(*mlp)
        self.out_dim = d

    def check_input(self, x: torch.Tensor) -> None:
        """Raise a one-line ``ValueError`` unless ``x`` is a uint8 tensor ``[..., H, W, C]`` of this encoder."""
        want = "uint8 [N, {}, {}, {}] (NHWC)".format(*self.image_shape)
        if not isinstance(x, torch.Tensor):
            raise ValueError(f"the Impala encoder takes a torch tensor, {want}; got {type(x).__name__}")
        shape = tuple(x.shape)
        h, w, c = self.image_shape
        if x.ndim >= 4 and shape[-3:] == (c, h, w) and (c, h, w) != (h, w, c):
            raise ValueError(f"the Impala encoder takes {want}; got {list(shape)}, which is channel-first (NCHW): "
                             "pass the frames as [N, H, W, C]")
        if x.ndim < 4 or shape[-3:] != (h, w, c):
            raise ValueError(f"the Impala encoder takes {want}; got shape {list(shape)}")
        if x.dtype != torch.uint8:
            raise ValueError(f"the Impala encoder takes {want}; got dtype {str(x.dtype).removeprefix('torch.')} "
                             "(pass the raw uint8 frames: it converts each batch to float itself)")

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Embed uint8 frames ``[..., H, W, C]`` → ``[..., out_dim]``; the float conversion is of this batch only."""
        self.check_input(x)
        lead = x.shape[:-3]
        x = x.reshape(-1, *self.image_shape).to(torch.float32) / 255.0  # encoders.py:84
        x = x.permute(0, 3, 1, 2)  # NHWC → NCHW (a channels-last view, no copy)
        for stack in self.stacks:
            x = stack(x)
            if self.dropout is not None:
                x = self.dropout(x)
        x = F.relu(x).permute(0, 2, 3, 1)  # back to NHWC: LayerNorm over channels, flatten in H, W, C order
        if self.conv_norm is not None:
            x = self.conv_norm(x)
        x = x.reshape(x.shape[0], -1)
        return self.mlp(x).reshape(*lead, self.out_dim)


def build_impala(name: str, image_shape: tuple[int, int, int] = IMAGE_SHAPE) -> ImpalaEncoder:
    """The encoder of OGBench's ``encoder_modules[name]`` (``encoders.py:139-144``) for frames of ``image_shape``."""
    if name not in IMPALA_VARIANTS:
        raise ValueError(f"unknown Impala encoder {name!r}; one of {', '.join(IMPALA_VARIANTS)}")
    return ImpalaEncoder(IMPALA_VARIANTS[name], image_shape)


def flax_param_names(encoder: ImpalaEncoder) -> dict[str, tuple[str, tuple[int, ...]]]:
    """Map each flax parameter path of OGBench's ``ImpalaEncoder`` to (torch parameter name, flax shape).

    Paths are "/"-joined as in ``flax.traverse_util.flatten_dict(params, sep="/")``: ``stack_blocks_{i}/Conv_{j}``
    (j = 0 the stack's first conv, then two per residual block), ``LayerNorm_0`` (over the conv output),
    ``MLP_0/Dense_{k}`` and ``MLP_0/LayerNorm_{k}``.
    """
    names: dict[str, tuple[str, tuple[int, ...]]] = {}

    def conv(flax_path: str, torch_path: str, conv2d: nn.Conv2d) -> None:
        o, i, kh, kw = conv2d.weight.shape
        names[f"{flax_path}/kernel"] = (f"{torch_path}.weight", (kh, kw, i, o))
        names[f"{flax_path}/bias"] = (f"{torch_path}.bias", (o,))

    def norm(flax_path: str, torch_path: str, ln: nn.LayerNorm) -> None:
        names[f"{flax_path}/scale"] = (f"{torch_path}.weight", tuple(ln.weight.shape))
        names[f"{flax_path}/bias"] = (f"{torch_path}.bias", tuple(ln.bias.shape))

    for i, stack in enumerate(encoder.stacks):
        conv(f"stack_blocks_{i}/Conv_0", f"stacks.{i}.conv", stack.conv)
        for b, block in enumerate(stack.blocks):
            conv(f"stack_blocks_{i}/Conv_{1 + 2 * b}", f"stacks.{i}.blocks.{b}.conv0", block.conv0)
            conv(f"stack_blocks_{i}/Conv_{2 + 2 * b}", f"stacks.{i}.blocks.{b}.conv1", block.conv1)
    if encoder.conv_norm is not None:
        norm("LayerNorm_0", "conv_norm", encoder.conv_norm)
    dense = [(j, m) for j, m in enumerate(encoder.mlp) if isinstance(m, nn.Linear)]
    norms = [(j, m) for j, m in enumerate(encoder.mlp) if isinstance(m, nn.LayerNorm)]
    for k, (j, lin) in enumerate(dense):
        names[f"MLP_0/Dense_{k}/kernel"] = (f"mlp.{j}.weight", (lin.in_features, lin.out_features))
        names[f"MLP_0/Dense_{k}/bias"] = (f"mlp.{j}.bias", (lin.out_features,))
    for k, (j, ln) in enumerate(norms):
        norm(f"MLP_0/LayerNorm_{k}", f"mlp.{j}", ln)
    return names


def flax_to_torch(name: str, value: np.ndarray) -> torch.Tensor:
    """One flax array in torch's layout: Conv HWIO → OIHW, Dense [in, out] → Linear [out, in], others as they are."""
    t = torch.as_tensor(np.asarray(value, dtype=np.float32))
    if name.endswith("kernel") and t.ndim == 4:
        return t.permute(3, 2, 0, 1).contiguous()
    if name.endswith("kernel") and t.ndim == 2:
        return t.t().contiguous()
    return t


def load_flax_params(encoder: ImpalaEncoder, params: Mapping[str, np.ndarray]) -> None:
    """Copy a flattened flax parameter tree (``"/"``-joined paths → arrays) of OGBench's ``ImpalaEncoder`` into
    ``encoder``; the paths and shapes must be exactly those of :func:`flax_param_names`."""
    names = flax_param_names(encoder)
    missing, extra = sorted(set(names) - set(params)), sorted(set(params) - set(names))
    if missing or extra:
        raise ValueError(f"flax parameters do not match this encoder: missing {missing[:3]}, unexpected {extra[:3]}")
    state = {}
    for path, (torch_name, shape) in names.items():
        if tuple(np.shape(params[path])) != shape:
            raise ValueError(f"flax parameter {path} has shape {list(np.shape(params[path]))}, expected {list(shape)}")
        state[torch_name] = flax_to_torch(path, params[path])
    encoder.load_state_dict(state, strict=True)
