"""The two input layouts of an encoder file, read from the file, and their check against a dataset's observations.

A *state* encoder takes ``s`` and ``g`` as float32 [N, obs_dim]; an *image* encoder takes them as
uint8 [N, 64, 64, 3], channel-last (NHWC), the frames of OGBench's visual datasets as they are
stored. :func:`classify` decides which from an input's dtype and shape as the file declares them
(an ONNX graph input, a ``torch.export`` placeholder) and refuses every other image layout in one
line: channels first (NCHW [N, 3, 64, 64]), float images, other sizes, other ranks. An embeddings
file has no layout: the inputs file it names by sha256 decides (its layout is ``None``).
:func:`check_observations` refuses an image encoder on a state dataset and a state encoder on a
visual one. Image batches stay uint8 (:func:`as_batch`): a whole image array is never converted.
"""

from __future__ import annotations

import numpy as np

from probe.core.errors import ProbeError
from probe.data.frames.checks import FRAME_SHAPE
from probe.data.observations import is_image_array

IMAGE_SHAPE = FRAME_SHAPE  # OGBench's visual frames: 64 x 64 RGB, channel-last (the data stage's one constant)
IMAGE_CONTRACT = "uint8 [N, 64, 64, 3] (NHWC)"
STATE_CONTRACT = "float32 [N, obs_dim]"
IMAGE_BATCH = 256  # image pairs per forward pass: a CNN's activations, not the frames, bound the memory


def _dims(shape) -> str:
    """``[N, 64, 64, 3]`` of a shape whose entries are sizes or None (symbolic); the first is the batch."""
    return "[" + ", ".join(["N"] + ["?" if d is None else str(d) for d in list(shape)[1:]]) + "]"


def classify(dtype, shape, where: str) -> bool:
    """Whether one input declared with ``dtype`` (a numpy dtype, None when unknown) and ``shape`` (a list of sizes,
    None for a symbolic size; None when the rank is unknown) is an image input (True) or a state input (False);
    ProbeError naming ``where`` (e.g. ``phi.onnx: input s``) for any other layout."""
    uint8 = dtype is not None and np.dtype(dtype) == np.uint8
    name = "an unknown type" if dtype is None else np.dtype(dtype).name
    if shape is None:
        return uint8
    rank = len(shape)
    if rank == 2:
        if uint8:
            raise ProbeError(f"{where} is uint8 {_dims(shape)}; probe feeds states as {STATE_CONTRACT} and images "
                             f"as {IMAGE_CONTRACT}")
        return False
    if rank != 4:
        raise ProbeError(f"{where} has rank {rank} ({name} {_dims(shape)}); probe feeds states as {STATE_CONTRACT} "
                         f"and images as {IMAGE_CONTRACT}")
    tail = tuple(shape[1:])
    if tail[0] in (1, 3) and tail[2] not in (1, 3):
        raise ProbeError(f"{where} is {name} {_dims(shape)}, channels first (NCHW); probe feeds images channel-last "
                         f"as OGBench stores them, {IMAGE_CONTRACT}: permute inside the model "
                         "(x.permute(0, 3, 1, 2))")
    if not uint8:
        raise ProbeError(f"{where} is {name} {_dims(shape)}; probe feeds images as {IMAGE_CONTRACT}, values "
                         "0-255: take uint8 and convert inside the model (x.float() / 255)")
    if any(d is not None and d != want for d, want in zip(tail, IMAGE_SHAPE)):
        raise ProbeError(f"{where} is uint8 {_dims(shape)}; probe's image encoders take {IMAGE_CONTRACT}, "
                         "OGBench's 64x64 RGB frames")
    return True


def pair_shape(s) -> str:
    """How an error names one batch's rows: ``of width 69`` for states, ``uint8 [N, 64, 64, 3]`` for images."""
    s = np.asarray(s)
    return f"of width {s.shape[1]}" if s.ndim == 2 else f"{s.dtype} {_dims(s.shape)}"


def pair_layout(layouts: dict[str, bool], source: str) -> bool:
    """The one layout of inputs ``s`` and ``g`` (``{name: is_image}``); ProbeError when they differ."""
    if len(set(layouts.values())) > 1:
        kinds = ", ".join(f"{n} {'an image' if v else 'a state'}" for n, v in layouts.items())
        raise ProbeError(f"{source}: its inputs are of two layouts ({kinds}); s and g must be alike")
    return next(iter(layouts.values()))


def as_batch(x, image: bool | None, who: str) -> np.ndarray:
    """One batch as the encoder takes it: uint8 [n, 64, 64, 3] for an image encoder (ProbeError for anything else),
    float32 otherwise; ``image`` None (layout unknown) keeps uint8 images uint8."""
    x = np.asarray(x)
    if image or (image is None and is_image_array(x)):
        if not is_image_array(x) or tuple(x.shape[1:]) != IMAGE_SHAPE:
            raise ProbeError(f"{who} takes images {IMAGE_CONTRACT}, but was given {x.dtype} {_dims(x.shape)}")
        return np.ascontiguousarray(x)
    return np.ascontiguousarray(x, np.float32)


def check_observations(encoder, observations, what: str) -> None:
    """ProbeError when ``encoder`` (an :class:`probe.analysis.encoders.base.Encoder`) cannot embed ``observations``
    (the dataset ``what``'s: the array, or its ``(shape, dtype)`` as an npz header gives them): an image encoder on
    states, a state encoder on images, images that are not 64 x 64 x 3, or a state encoder of another width."""
    shape, dtype = observations if isinstance(observations, tuple) else (observations.shape, observations.dtype)
    shape = tuple(int(d) for d in shape)
    image = np.dtype(dtype) == np.uint8 and len(shape) == 4
    if encoder.image is None:
        return  # an embeddings file: the sha256 of its inputs file decides
    if image and not encoder.image:
        raise ProbeError(f"{encoder.describe()} is a state encoder (s, g {STATE_CONTRACT}), but {what} is a visual "
                         f"dataset (observations {IMAGE_CONTRACT}); give an image encoder, inputs s and g "
                         f"{IMAGE_CONTRACT} (docs/encoders.md)")
    if image and shape[1:] != IMAGE_SHAPE:
        raise ProbeError(f"{what} has images {_dims(shape)}; image encoders take {IMAGE_CONTRACT}")
    if not image:  # a state dataset: an image encoder is refused there, a state encoder of another width too
        encoder.check_width(shape[1] if len(shape) > 1 else 1, what)
