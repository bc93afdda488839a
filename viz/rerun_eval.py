"""Rerun recording of `probe eval --record`: evaluation episodes on the maze (rerun-sdk 0.41).

The scene is 3-D with z up (rerun's 2-D views always draw y down, which would mirror the
maze): everything lies on the maze floor in world x-y, seen from above, as OGBench's own
top-down camera shows it. Entities:

- ``maze/walls``: Boxes3D, one per wall cell of the OGBench maze map (static);
- ``maze/floor``: flat Boxes3D, one per free cell (static);
- ``episodes/task<t>/ep<e>_<success|failure>``: AnyValues (task, episode, success, length);
  under it ``path`` (LineStrips3D, the whole x-y path, T+1 points, static), ``start`` and
  ``goal`` (Points3D, static), ``subgoals`` (Points3D, every decoded subgoal, static),
  and on the ``step`` sequence timeline ``agent`` (Points3D, one point per step),
  ``subgoal`` (Points3D, the decoded subgoal, logged at each decoded step so that the
  latest one shows while scrubbing) and ``subgoal_ray`` (LineStrips3D, agent → subgoal).

The blueprint has a top-down 3-D view per task (its episodes over the maze).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from viz.rrd_file import atomic_recording

SUCCESS_COLOR = (44, 160, 44)
FAILURE_COLOR = (214, 39, 40)
START_COLOR = (31, 119, 180)
GOAL_COLOR = (227, 119, 194)  # OGBench draws the goal pink
SUBGOAL_COLOR = (255, 200, 0)
AGENT_COLOR = (255, 255, 255)
WALL_COLOR = (200, 200, 200)
FLOOR_COLOR = (40, 48, 70)
PATH_Z, MARKER_Z = 0.05, 0.15  # heights above the floor, so lines and points draw over it


def episode_entity(task_id: int, episode: int, success: float) -> str:
    """Entity path of one episode, its outcome in the name (``episodes/task3/ep0_success``)."""
    return f"episodes/task{int(task_id)}/ep{int(episode)}_{'success' if success > 0.5 else 'failure'}"


def _xyz(xy: np.ndarray, z: float) -> np.ndarray:
    xy = np.asarray(xy, np.float32).reshape(-1, 2)
    return np.concatenate([xy, np.full((len(xy), 1), z, np.float32)], axis=1)


def _log_maze(rec, maze: dict) -> None:
    # rerun (~0.3 s) only when a recording is written: this module is imported on paths that write none
    import rerun as rr

    u, h = maze["unit"], maze["wall_height"]
    walls, free = maze["walls"], maze["free"]
    solid = rr.components.FillMode.Solid
    rec.log("maze/walls", rr.Boxes3D(centers=_xyz(walls, h / 2), half_sizes=[[u / 2, u / 2, h / 2]] * len(walls),
                                     colors=[WALL_COLOR], fill_mode=solid), static=True)
    rec.log("maze/floor", rr.Boxes3D(centers=_xyz(free, -0.01), half_sizes=[[u / 2, u / 2, 0.01]] * len(free),
                                     colors=[FLOOR_COLOR], fill_mode=solid), static=True)


def _is_frames(states) -> bool:
    return getattr(states, "dtype", None) == np.uint8 and getattr(states, "ndim", 0) == 4


def _log_frames(rec, ent: str, frames: np.ndarray) -> None:
    """What a visual agent saw: its uint8 frames (T+1, H, W, C) as one image per step on the ``step`` timeline."""
    import rerun as rr

    for t, frame in enumerate(frames):
        rec.set_time("step", sequence=t)
        rec.log(f"{ent}/frame", rr.Image(frame))
    rec.reset_time()


def _log_episode(rec, ep: dict, decoded: dict | None, unit: float) -> str:
    # rerun (~0.3 s) only when a recording is written: this module is imported on paths that write none
    import rerun as rr

    ent = episode_entity(ep["task_id"], ep["episode"], ep["success"])
    frames = ep["states"] if _is_frames(ep["states"]) else None
    if frames is not None:
        _log_frames(rec, ent, frames)
        if ep.get("xy") is None:  # no maze (manipulation): the frames are the whole episode
            rec.log(ent, rr.AnyValues(task_id=int(ep["task_id"]), episode=int(ep["episode"]),
                                      success=float(ep["success"]), length=len(frames) - 1), static=True)
            return ent
    xy = np.asarray(ep["xy"] if frames is not None else ep["states"], np.float32)[:, :2]
    goal_xy = ep["goal_xy"] if frames is not None else np.asarray(ep["goal"])[:2]
    T = len(xy)
    color = SUCCESS_COLOR if ep["success"] > 0.5 else FAILURE_COLOR
    outcome = "success" if ep["success"] > 0.5 else "failure"
    rec.log(ent, rr.AnyValues(task_id=int(ep["task_id"]), episode=int(ep["episode"]), success=float(ep["success"]),
                              length=int(T - 1)), static=True)
    rec.log(f"{ent}/path", rr.LineStrips3D([_xyz(xy, PATH_Z)], colors=[color], radii=[0.02 * unit],
                                           labels=[f"task {ep['task_id']} ep {ep['episode']}: {outcome}"]), static=True)
    rec.log(f"{ent}/start", rr.Points3D(_xyz(xy[:1], MARKER_Z), colors=[START_COLOR], radii=[0.1 * unit],
                                        labels=["start"]), static=True)
    rec.log(f"{ent}/goal", rr.Points3D(_xyz(goal_xy, MARKER_Z), colors=[GOAL_COLOR],
                                       radii=[0.1 * unit], labels=["goal"]), static=True)
    steps = rr.TimeColumn("step", sequence=np.arange(T))
    rec.send_columns(f"{ent}/agent", indexes=[steps],
                     columns=rr.Points3D.columns(positions=_xyz(xy, MARKER_Z)).partition([1] * T))
    if decoded is not None and len(decoded["steps"]):
        K = len(decoded["steps"])
        sub = _xyz(decoded["xy"], MARKER_Z)
        labels = [f"subgoal t={t} cos={c:.2f}" for t, c in zip(decoded["steps"], decoded["cosine"])]
        rec.log(f"{ent}/subgoals", rr.Points3D(sub, colors=[SUBGOAL_COLOR + (110,)], radii=[0.05 * unit]), static=True)
        at = rr.TimeColumn("step", sequence=np.asarray(decoded["steps"], np.int64))
        rec.send_columns(f"{ent}/subgoal", indexes=[at],
                         columns=rr.Points3D.columns(positions=sub, labels=labels).partition([1] * K))
        rays = np.stack([_xyz(xy[decoded["steps"]], MARKER_Z), sub], axis=1)  # (K, 2, 3)
        rec.send_columns(f"{ent}/subgoal_ray", indexes=[at],
                         columns=rr.LineStrips3D.columns(strips=list(rays)).partition([1] * K))
        rec.log(f"{ent}/subgoal", rr.Points3D.from_fields(colors=[SUBGOAL_COLOR], radii=[0.12 * unit]), static=True)
        rec.log(f"{ent}/subgoal_ray", rr.LineStrips3D.from_fields(colors=[SUBGOAL_COLOR], radii=[0.015 * unit]),
                static=True)
    rec.log(f"{ent}/agent", rr.Points3D.from_fields(colors=[AGENT_COLOR], radii=[0.1 * unit]), static=True)
    return ent


def write_eval_recording(path: str | Path, maze: dict, episodes: list[dict], decoded: list[dict | None],
                         application_id: str = "probe_eval") -> dict:
    """Save an .rrd of evaluation episodes on the maze (through a temp file and a rename).

    ``maze`` from :func:`probe.envs.maze.maze_geometry` (None: a manipulation env, frames only); ``episodes`` as
    ``probe.evaluation.evaluate.evaluate(record=True)`` returns them (``states``, ``goal``, ``task_id``,
    ``episode``, ``success``); ``decoded[i]``
    the :func:`probe.evaluation.subgoal_decode.decode_subgoals` of episode i (None: no subgoals drawn).
    Returns facts: ``path`` and the episode ``entities``.
    """
    # rerun (~0.3 s) only when a recording is written: this module is imported on paths that write none
    import rerun as rr
    import rerun.blueprint as rrb

    path = Path(path)
    with atomic_recording(path, application_id) as rec:
        if maze is None:  # a manipulation env's episodes: their frames, one image view
            entities = [_log_episode(rec, ep, dec, 1.0) for ep, dec in zip(episodes, decoded)]
            rec.send_blueprint(rrb.Blueprint(rrb.Spatial2DView(origin="/episodes", name="what the agent saw"),
                                             rrb.TimePanel(state="expanded"), collapse_panels=True))
            return {"path": str(path), "entities": entities}
        rec.log("/", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        _log_maze(rec, maze)
        entities = [_log_episode(rec, ep, dec, maze["unit"]) for ep, dec in zip(episodes, decoded)]
        x0, x1, y0, y1 = maze["bounds"]
        centre, span = ((x0 + x1) / 2, (y0 + y1) / 2), max(x1 - x0, y1 - y0)
        eye = rrb.EyeControls3D(position=(centre[0], centre[1], 1.3 * span),
                                look_target=(centre[0], centre[1], 0.0), eye_up=(0.0, 1.0, 0.0))
        tasks = sorted({int(ep["task_id"]) for ep in episodes})
        frames = {t: [f"/{e}/frame" for e, ep in zip(entities, episodes) if int(ep["task_id"]) == t
                      and _is_frames(ep["states"])] for t in tasks}
        views = [rrb.Spatial3DView(origin="/", contents=["/maze/**", f"/episodes/task{t}/**",
                                                         *(f"- {f}" for f in frames[t])], name=f"task {t}",
                                   eye_controls=eye) for t in tasks]
        if any(frames.values()):  # beside the maze, what the agent saw
            views = [rrb.Horizontal(view, rrb.Spatial2DView(origin=f"/episodes/task{t}", contents=frames[t],
                                                            name=f"task {t}: frames"))
                     for view, t in zip(views, tasks)]
        layout = rrb.Tabs(*views) if len(views) > 1 else (views[0] if views else rrb.Spatial3DView(origin="/"))
        rec.send_blueprint(rrb.Blueprint(layout, rrb.TimePanel(state="expanded"), collapse_panels=True))
    return {"path": str(path), "entities": entities}
