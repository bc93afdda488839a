"""Visual against state on the same segments: a visual dataset's methods paired with runs trained on its state twin.

A visual dataset rendered from a state dataset (``visual-humanoidmaze-medium-navigate-v0`` from the humanoid
sample: the same qpos, qvel, actions and terminals, frame by frame) has the same segments, row for row, and so the
same labels and references. A run trained on the state dataset (``--state-run carl=DIR``) is embedded over the
state dataset's segments under the name ``state-<name>`` and searched beside the visual methods; its per-reference
agreement is paired with that of the visual method ``<name>`` through the one paired difference of
:func:`probe.analysis.neighbours.study.comparisons` (clustered bootstrap over the references' trajectories).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from probe.analysis.neighbours import search as searching
from probe.config import defaults as config
from probe.core.errors import ProbeError
from probe.core.runtime import Runtime

STATE_PREFIX = "state-"  # the name a state run is searched under: state-<the visual method it pairs with>
QPOS_TOLERANCE = 1e-5  # the two datasets' qpos agree to this (float32 copies of the same states)


@dataclass(frozen=True)
class StatePairing:
    """The state twin of a visual dataset and the runs trained on it, by the visual method each pairs with."""

    ref: object  #: the state dataset (probe.data.datasets.DatasetRef)
    data: dict  #: its arrays
    sha: str  #: sha256 of its train file
    runs: dict  #: {visual method or encoder name: (state run directory, its config)}

    def names(self) -> list[str]:
        """The names the state runs are searched under, in order."""
        return [state_name(key) for key in self.runs]


def state_name(paired: str) -> str:
    """The name a state run paired with the visual method ``paired`` is searched under."""
    return STATE_PREFIX + paired


def check_aligned(visual: dict, state: dict, where: str) -> None:
    """ProbeError unless the two datasets hold the same steps, trajectory ends and qpos (so the same segments)."""
    if len(visual["observations"]) != len(state["observations"]):
        raise ProbeError(f"{where} has {len(state['observations'])} steps, the visual dataset "
                         f"{len(visual['observations'])}: their segments do not align")
    if not np.array_equal(np.asarray(visual["terminals"], bool), np.asarray(state["terminals"], bool)):
        raise ProbeError(f"{where}: its trajectory ends differ from the visual dataset's: their segments do not align")
    gap = float(np.abs(np.asarray(visual["qpos"], np.float64) - np.asarray(state["qpos"], np.float64)).max())
    if gap > QPOS_TOLERANCE:
        raise ProbeError(f"{where}: its qpos differs from the visual dataset's by up to {gap:.3g}: not the states "
                         "the frames were rendered from")


def state_env(name: str, state_dataset: str | Path | None) -> str:
    """The state twin's name of the visual dataset ``name`` (``visual-`` dropped); ProbeError for a dataset
    that is not visual and no ``state_dataset`` given."""
    if state_dataset is None and not config.is_visual(name):
        raise ProbeError(f"--state-run pairs a visual dataset's methods with runs on its state twin, and {name} is "
                         "not visual; pass --state-dataset to name the other dataset")
    return name.removeprefix(config.VISUAL_PREFIX)


def check_state_pairing(state_runs: dict | None, state_dataset: str | Path | None, loaded: tuple,
                        names: list[str], seed: int, log: Callable[[str], None]) -> StatePairing | None:
    """The state pairing of ``--state-run NAME=DIR`` (``state_runs``: ``{name: run directory}``) on
    ``state_dataset`` (default: the visual dataset's state twin, resolved as ``--env`` resolves it), checked:
    every name one of ``names`` (the methods and encoders searched), the state dataset's segments those of the
    visual dataset ``loaded`` ((ref, data, sha): :func:`check_aligned`), every run trained on it
    (:func:`probe.analysis.neighbours.search.method_runs`). None without ``state_runs``. Nothing is written."""
    # MuJoCo and ogbench only on this path: NeighbourOptions imports this module's callers
    from probe.analysis.neighbours.replay import load_humanoid_dataset

    if not state_runs:
        if state_dataset is not None:
            raise ProbeError("--state-dataset names the dataset of --state-run's runs: give --state-run too")
        return None
    unknown = [key for key in state_runs if key not in names]
    if unknown:
        raise ProbeError(f"--state-run {unknown[0]}=...: {unknown[0]!r} is not a method or encoder searched "
                         f"({', '.join(names)}); name the visual method the state run pairs with")
    ref, data, _ = loaded
    sref, sdata, ssha = load_humanoid_dataset(state_env(ref.name, state_dataset), state_dataset)
    check_aligned(data, sdata, f"the state dataset {sref.train_path}")
    runs = searching.method_runs(list(state_runs), Path("."), sref, ssha, seed,
                                 {key: Path(v) for key, v in state_runs.items()})
    log(f"state pairing: {', '.join(f'{state_name(key)} ({d})' for key, (d, _) in runs.items())} on {sref.name} "
        f"({sref.source}), the same {len(sdata['observations'])} steps")
    return StatePairing(sref, sdata, ssha, runs)


def embed_state(pairing: StatePairing, index, runtime: Runtime | None = None) -> tuple[dict, dict]:
    """``{state-<name>: (embeddings, info, SegmentIndex)}`` of every state run over the state dataset's segments
    (the rows of ``index``, the visual dataset's), each info naming the visual method it pairs with
    (``state_of``) and its dataset; and the seconds per run."""
    # torch and the models (~0.7 s) only once a run is embedded
    from probe.analysis.encoders.inputs import segments_for
    from probe.analysis.encoders.run_dir import RunEncoder

    encoders = [RunEncoder(d, state_name(key)) for key, (d, _) in pairing.runs.items()]
    per_method, timings = searching.embed_all(encoders, segments_for(pairing.data, index, pairing.sha), runtime)
    for key in pairing.runs:
        per_method[state_name(key)][1].update(state_of=key, dataset=pairing.ref.name)
    return per_method, timings


def state_pairs(infos: dict[str, dict]) -> list[tuple[str, str]]:
    """``(visual method, state run)`` of every state run in ``infos`` (each method's run info) whose visual
    method is there too: the paired differences visual - state."""
    return [(i["state_of"], m) for m, i in infos.items() if i.get("state_of") in infos]
