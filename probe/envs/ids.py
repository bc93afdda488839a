"""OGBench envs by id, from the known list only.

``gymnasium.make("module:Env")`` imports ``module`` before it looks the id up, so an env id
read from a run's ``config.json`` or typed by a user could run code. Every env probe makes
goes through :func:`make_env`, which accepts only the ids that OGBench itself registers.
"""

from __future__ import annotations

import functools

from probe.core.errors import ProbeError


@functools.lru_cache(maxsize=1)
def known_env_ids() -> frozenset[str]:
    """Every env id that OGBench registers with gymnasium (entry points inside ``ogbench``)."""
    # gymnasium and OGBench's envs (~0.3 s) only when an env is made or an id checked
    import gymnasium
    import ogbench  # noqa: F401  (registers the envs)

    return frozenset(k for k, spec in gymnasium.registry.items()
                     if isinstance(spec.entry_point, str) and spec.entry_point.startswith("ogbench."))


def check_env_id(env_id: str) -> str:
    """``env_id`` when it is a known OGBench env id; a ProbeError naming it otherwise."""
    if not isinstance(env_id, str) or env_id not in known_env_ids():
        raise ProbeError(f"unknown OGBench env id {env_id!r}: expected one such as 'pointmaze-medium-v0' "
                         "(only ids that OGBench registers are accepted)")
    return env_id


def make_env(env_id: str, **kwargs):
    """``gymnasium.make(env_id, **kwargs)`` for a known OGBench env id (see :func:`check_env_id`)."""
    # gymnasium and OGBench's envs (~0.3 s) only when an env is made or an id checked
    import gymnasium

    check_env_id(env_id)
    try:
        return gymnasium.make(env_id, **kwargs)
    except gymnasium.error.Error as exc:
        raise ProbeError(f"cannot make OGBench env {env_id!r}: {exc}") from None


MAZE_FAMILIES = ("pointmaze", "antmaze", "humanoidmaze")  # observations start with the agent's (x, y)


def check_xy_family(family: str) -> None:
    """ProbeError for a family whose observation has no global (x, y) in its first columns
    (``--drop-xy`` masks those two columns, :mod:`models.input_mask`)."""
    if family not in MAZE_FAMILIES:
        raise ProbeError(f"--drop-xy needs a maze env ({', '.join(MAZE_FAMILIES)}): {family} observations "
                         "have no agent (x, y) in their first two columns")
