"""What ``probe data info`` reports of a dataset: its files, sizes, shapes, hashes and, for humanoids, behaviours."""

from __future__ import annotations

from pathlib import Path

from probe.config.defaults import base_family
from probe.core.errors import ProbeError
from probe.data import behaviours, datasets
from probe.data.filters import check_transitions


def dataset_info(target: str, env: str | None = None) -> dict:
    """The facts of the dataset ``target`` (a name, an env short name or a path to an .npz; ``env`` names the
    family of a file named outside every family): :func:`probe.data.datasets.describe`'s, each file checked
    to hold a transition, and ``behaviour`` statistics for a humanoid file (state or visual) with ``qpos`` and
    ``qvel``."""
    if target.endswith(".npz") or Path(target).expanduser().exists():
        ref = datasets.find_dataset(dataset_path=target)
    else:
        ref = datasets.find_dataset(target)
        if ref is None:
            name = datasets.canonical_name(target)
            raise ProbeError(f"no dataset {name!r} found in {datasets.ogbench_dir()} or {datasets.data_dir()}; "
                             + (f"run `probe data generate {name}`" if datasets.can_generate(name) else
                                "probe cannot generate it: give the path of its .npz"))
    info = datasets.describe(ref, env)
    for split in ("train", "val"):  # describe's checks are the loader's; a run also needs a transition
        if info[split] is not None:
            check_transitions(info[split]["steps"], info[split]["trajectories"], info[split]["path"])
    if base_family(info["family"]) == "humanoidmaze":  # a visual humanoid's qpos and qvel are its state twin's
        raw = datasets.read_members(ref.train_path, info["family"])
        if "qpos" in raw and "qvel" in raw:
            info["behaviour"] = behaviours.behaviour_stats(raw["qpos"], raw["qvel"], raw["terminals"])
    return info


def info_lines(info: dict) -> list[str]:
    """The text ``probe data info`` prints of :func:`dataset_info`'s facts, one line each."""
    lines = [f"dataset   {info['name']}",
             f"source    {info['source']}" + (f" ({info['generator']})" if info.get("generator") else "")]
    if info.get("note"):
        lines.append(f"note      {info['note']}")
    for split in ("train", "val"):
        lines += _split_lines(split, info[split])
    for key, value in info.get("behaviour", {}).items():
        lines.append(f"behaviour {key}: {value:.4g}" if isinstance(value, float) else f"behaviour {key}: {value}")
    return lines


def _split_lines(split: str, s: dict | None) -> list[str]:
    """The lines of one file (train or val) of :func:`info_lines`."""
    if s is None:
        return [f"{split:<9} (no file)"]
    shapes = ", ".join(f"{k} {tuple(v)}" for k, v in s["shapes"].items())
    lines = [f"{split:<9} {s['path']}", f"          {s['steps']} steps, {s['trajectories']} trajectories; {shapes}"]
    if s.get("frames"):
        f = s["frames"]
        lines.append(f"          frames {tuple(f['shape'])} {f['dtype']}, {f['layout']}")
    lines.append(f"          sha256 {s['sha256']}")
    if s["ignored"]:
        lines.append(f"          ignored (not read): {', '.join(s['ignored'])}")
    return lines
