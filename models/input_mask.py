"""The xy input mask (``drop_xy``): φ(s, g) without the observation's global (x, y).

A training config key (``cfg["drop_xy"] = True``; absent or False: the paper's φ). In every
maze family of OGBench (pointmaze, antmaze, humanoidmaze) the observation's first two
columns are the agent's (x, y) in the maze (the torso's, for the humanoid); with the key set,
φ sees them as zero in both s and g, so it cannot tell where in the maze a segment is and
must represent it by what the body does. The mask sits in φ itself (a forward pre-hook
installed by :func:`install`, called where the method is built), so training, embedding,
``probe umap``, ``probe neighbours`` and a reloaded checkpoint all see the same φ; the
first layer's weights on the two columns receive no gradient and stay at their
initialisation, which the output never depends on.
"""

from __future__ import annotations

import torch

XY_COLUMNS = (0, 1)  # (x, y) of the agent in the observation of every OGBench maze family


def wanted(cfg: dict) -> bool:
    """Whether a config asks for φ without (x, y)."""
    return bool(cfg.get("drop_xy", False))



def zero_xy(x: torch.Tensor) -> torch.Tensor:
    """A copy of a (..., obs_dim) tensor with the (x, y) columns set to zero."""
    out = x.clone()
    out[..., list(XY_COLUMNS)] = 0
    return out


def _mask_inputs(_module, args):
    """Forward pre-hook of φ(s, g): the same call with (x, y) zeroed in s and g."""
    s, g, *rest = args
    return (zero_xy(s), zero_xy(g), *rest)


def install(phi: torch.nn.Module, cfg: dict) -> torch.nn.Module:
    """``phi`` (a φ(s, g) module) with its inputs' (x, y) masked when ``cfg`` asks for it
    (:func:`wanted`); unchanged otherwise. Parameters and state-dict keys stay the same."""
    if wanted(cfg):
        phi.register_forward_pre_hook(_mask_inputs)
    return phi
