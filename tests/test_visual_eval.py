"""`probe eval` on OGBench's visual envs: the agent acts on rendered frames, and the recording shows them."""

import numpy as np
import pytest
import rerun as rr
from test_visual_training import QUIET, _frames_data, _visual_agent_cfg

from probe.evaluation.evaluate import EvalOptions, evaluate_run
from probe.training.loop import train


def _frames_of(path):
    """{entity: steps} of the frame images an .rrd holds, read back chunk by chunk."""
    out = {}
    for chunk in rr.chunk.RrdReader(str(path)).stream():
        entity = str(chunk.entity_path)
        if entity.endswith("/frame") and not chunk.is_static:
            out[entity] = out.get(entity, 0) + chunk.num_rows
    return out


@pytest.mark.slow
@pytest.mark.parametrize("env_name,action_dim,maze", [("visual-cube-single-v0", 5, False),
                                                       ("visual-antmaze-medium-v0", 8, True)])
def test_visual_agent_evaluates_on_frames_and_records_them(tmp_path, env_name, action_dim, maze):
    data = _frames_data(action_dim=action_dim)
    cfg = dict(_visual_agent_cfg("hiql", 2), env_name=env_name)
    run = tmp_path / "hiql" / "seed2"
    train([cfg], [run], data, None, QUIET)
    result = evaluate_run(run, EvalOptions(episodes=1, tasks=[1], record=True, max_steps=40), QUIET)
    assert result["tasks"][0]["episodes"] == 1 and 0.0 <= result["overall_success"] <= 1.0
    saved = np.load(run / "eval_trajectories.npz", allow_pickle=False)
    frames = saved["states_0"]
    assert frames.dtype == np.uint8 and frames.shape == (41, 64, 64, 3) and result["tasks"][0]["mean_length"] == 40
    assert frames.std() > 0  # a rendered scene, not a blank buffer
    assert ("xy_0" in saved) is maze
    recorded = _frames_of(run / "eval.rrd")
    assert len(recorded) == 1 and list(recorded.values())[0] == len(frames)
