"""Evaluation in the real OGBench pointmaze env, and a tiny probe train + probe eval through the CLI."""

import json

import numpy as np
import torch
from support import build_agent

from probe.cli.main import main
from probe.config import defaults as config
from probe.core.runtime import Runtime
from probe.evaluation.evaluate import EvalOptions, evaluate, make_env, run_episode


class OraclePolicy:
    """The dataset generator's expert (OGBench's oracle subgoal direction), in the agents' act() interface."""

    def __init__(self, env):
        self.env = env

    def act(self, obs, goal, temperature=0.0, generator=None):
        u = self.env.unwrapped
        subgoal, _ = u.get_oracle_subgoal(np.asarray(obs[0], dtype=np.float64), np.asarray(goal[0], dtype=np.float64))
        d = np.asarray(subgoal) - obs[0].numpy()
        a = torch.as_tensor(d / (np.linalg.norm(d) + 1e-6), dtype=torch.float32)[None]
        return a.clamp(-1, 1), torch.zeros(1, 1)


def test_one_episode_end_to_end_in_pointmaze():
    env = make_env("pointmaze-medium-v0")
    cfg = config.agent_config("hiql", "pointmaze-medium-navigate-v0")
    cfg.update(actor_hidden=(16,), value_hidden=(16,))
    torch.manual_seed(0)
    agent = build_agent(2, 2, cfg)
    res = run_episode(agent, env, task_id=1, seed=0, options=EvalOptions(record=True))
    assert res["length"] == 1000 and res["success"] == 0.0  # task 1 crosses the maze: no untrained luck
    assert res["states"].shape == (1001, 2) and res["subgoals"].shape == (1000, 10)
    np.testing.assert_allclose(np.linalg.norm(res["subgoals"], axis=1), np.sqrt(10), rtol=1e-5)
    np.testing.assert_allclose(res["goal"], env.unwrapped.task_infos[0]["goal_xy"], atol=1.0)
    again = run_episode(agent, env, task_id=1, seed=0, options=EvalOptions(record=True))
    np.testing.assert_array_equal(again["states"], res["states"])  # seeded reset, deterministic policy


def test_success_is_detected_and_ends_the_episode():
    env = make_env("pointmaze-medium-v0")
    result = evaluate(OraclePolicy(env), "pointmaze-medium-v0", EvalOptions(episodes=1, tasks=[3, 5]),
                      Runtime(progress=False))
    assert [r["task_id"] for r in result["tasks"]] == [3, 5]
    assert result["overall_success"] == 1.0 and all(r["mean_length"] < 1000 for r in result["tasks"])


def test_cli_train_then_eval(tmp_path, tiny_pointmaze, capsys):
    out = tmp_path / "runs"
    rc = main(["train", "--agent", "hiql+carl", "--dataset", str(tiny_pointmaze), "--env", "pointmaze",
               "--steps", "4", "--batch-size", "16", "--out", str(out), "--no-progress"])
    assert rc == 0
    run = out / tiny_pointmaze.name.removesuffix(".npz") / "hiql+carl" / "seed0"
    saved = json.loads((run / "config.json").read_text())
    assert saved["rep_dim"] == 100 and saved["lambda_aux"] == 0.3 and saved["env_name"] == "pointmaze-medium-v0"
    assert main(["train", "--agent", "hiql+carl", "--dataset", str(tiny_pointmaze), "--steps", "4",
                 "--batch-size", "32", "--out", str(out), "--no-progress"]) == 2  # another batch size: refused
    assert "other settings" in capsys.readouterr().err
    rc = main(["eval", str(run), "--episodes", "1", "--tasks", "3", "--record", "--no-progress"])
    assert rc == 0
    with np.load(run / "eval_trajectories.npz") as traj:
        assert list(traj["task_id"]) == [3] and traj["subgoals_0"].shape[1] == 100
        assert len(traj["states_0"]) == len(traj["subgoals_0"]) + 1
    result = json.loads((run / "eval.json").read_text())
    assert result["agent"] == "hiql+carl" and result["step"] == 4 and result["episodes_per_task"] == 1
    assert [t["task_id"] for t in result["tasks"]] == [3] and 0.0 <= result["overall_success"] <= 1.0
    assert "overall" in capsys.readouterr().out
    assert main(["eval", str(run), "--tasks", "9", "--no-progress"]) == 2
