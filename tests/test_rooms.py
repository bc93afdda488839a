"""Five rooms: identical up to translation, disconnected; the generator's data; a tiny probe rooms run."""

import json

import numpy as np
import pytest

from probe.cli.main import main
from probe.envs import rooms


def test_rooms_are_identical_up_to_translation():
    for n, per_row in ((5, 5), (20, 5)):
        world = rooms.Rooms(n, per_row)
        rel = [{(x - o[0], y - o[1]) for (x, y) in world.free if world.room_of((x, y)) == r}
               for r in range(n) for o in [rooms.room_origin(r, per_row)]]
        assert all(cells == rel[0] for cells in rel) and len(rel[0]) == len(rooms.free_cells())
        rng = np.random.default_rng(n)
        cells = rooms.free_cells()
        for _ in range(300):
            cell, action = cells[rng.integers(len(cells))], rng.uniform(-1, 1, 2)
            goal = cells[rng.integers(len(cells))]
            ref = world.step(cell + rooms.room_origin(0, per_row), action) - rooms.room_origin(0, per_row)
            ref_dir = world.oracle_direction(cell + rooms.room_origin(0, per_row), goal + rooms.room_origin(0, per_row))
            for r in range(1, n):
                o = rooms.room_origin(r, per_row)
                np.testing.assert_array_equal(world.step(cell + o, action) - o, ref)
                assert world.oracle_direction(cell + o, goal + o) == ref_dir


def test_rooms_are_disconnected_and_data_stays_in_its_room():
    world = rooms.Rooms(5)
    reach = world._distances((1, 1))
    assert {world.room_of(c) for c in reach} == {0}
    assert world.distance((1, 1), (1, 1)) == 0 and world.distance((1, 3), (1, 1)) == reach[(1, 3)] == 2
    assert world.distance(np.array([1, 1]) + rooms.room_origin(3), (1, 1)) is None  # another room: unreachable
    data = rooms.generate(world, [0, 3], episodes_per_room=2, episode_steps=50, seed=0)
    assert data["observations"].shape == (2 * 2 * 51, 2) and data["terminals"].sum() == 4
    room = np.array([world.room_of(xy) for xy in data["observations"]])
    assert set(room[:102]) == {0} and set(room[102:]) == {3}
    assert all((int(x), int(y)) in world.free for x, y in data["observations"])
    steps = np.abs(np.diff(data["observations"], axis=0)).sum(1)[data["valids"][:-1] > 0]
    assert set(np.unique(steps)) <= {0.0, 1.0}  # one cell or a wall bump per step


@pytest.mark.slow
def test_probe_rooms_tiny_run(tmp_path, capsys):
    rc = main(["rooms", "--steps", "10", "--batch-size", "32", "--out", str(tmp_path), "--no-progress"])
    assert rc == 0
    out = json.loads((tmp_path / "rooms5" / "rooms-seed0.json").read_text())
    assert set(out["agents"]) == {"hiql", "hiql+carl"} and out["train_rooms"] == [0]
    assert all(len(a["rooms"]) == 5 for a in out["agents"].values())
    cfg = json.loads((tmp_path / "rooms5" / "hiql+carl" / "seed0" / "config.json").read_text())
    assert cfg["aux_dataset_sha256"] and cfg["k"] == 4 and cfg["rep_dim"] == 100
    assert "held_out_solved" in capsys.readouterr().out


def test_floors_on_a_constructed_room():
    """Hand-derived floors in ROOM: +x solves only task 4 ((2,2) -> (6,2)), -y only task 3 ((4,7) -> (4,1),
    straight up through the doorway), -x and +y none; greedy stalls below the wall on tasks 1, 2 and 5."""
    from probe.envs import rooms

    world = rooms.Rooms(5)
    floors = rooms.floors(world, [1, 2, 3, 4])
    assert floors["constant +x"]["success"] == pytest.approx(0.2)
    assert floors["constant -y"]["success"] == pytest.approx(0.2)
    assert floors["constant -x"]["success"] == 0.0 and floors["constant +y"]["success"] == 0.0
    assert floors["greedy"]["success"] == pytest.approx(0.4)  # tasks 3 and 4: straight lines
    assert floors["constant +x"]["solved"] == 0 and floors["greedy"]["rooms"] == 4
    assert 0.0 <= floors["random"]["success"] <= 1.0


def test_invariance_probe_on_constructed_encoders():
    """φ(s, g) = g − s is translation invariant: cos 1 across rooms. A φ that names only the room
    (one-hot of the room index) gives cos 0 across rooms. A constant φ gives 1 for the same and the
    unrelated pairs alike, which is why the chance level is reported beside it."""
    from probe.analysis.rooms.probes import invariance, local_pairs

    world = rooms.Rooms(5)
    s, g = local_pairs()
    n = len(rooms.free_cells())
    assert len(s) == n * (n - 1) and not np.any(np.all(s == g, axis=1))
    inv = invariance(lambda s, g: np.c_[g - s, np.ones(len(s))], world, [0, 1, 2])
    assert inv["mean_cos"] == pytest.approx(1.0) and inv["room_pairs"] == 3 and inv["chance_cos"] < 0.9
    room_of = lambda s, g: np.eye(5)[[world.room_of(x) for x in s]]  # noqa: E731
    inv = invariance(room_of, world, [0, 1, 2, 3, 4])
    assert inv["mean_cos"] == pytest.approx(0.0) and inv["room_pairs"] == 10 and inv["chance_cos"] == pytest.approx(0.0)
    inv = invariance(lambda s, g: np.ones((len(s), 3)), world, [0, 4])
    assert inv["mean_cos"] == pytest.approx(1.0) and inv["chance_cos"] == pytest.approx(1.0)


def test_oracle_subgoal_on_a_constructed_room():
    """From (1, 1) to (7, 7) in room 0 the shortest path leaves through the doorway (4, 4); with the
    moves tried in the order +x, -x, +y, -y it runs (2, 1), (3, 1), (4, 1), (4, 2): the subgoal 4 moves
    ahead is (4, 2). A goal 2 moves away is itself the subgoal. In room 3 the same, translated. The
    policy feeds [s; φ(s, w)] or φ(s, w) to the low actor (a constructed agent whose φ is w − s and whose
    low actor returns its input's last two entries)."""
    from probe.analysis.rooms.probes import oracle_subgoal, oracle_subgoal_policy

    world = rooms.Rooms(5)
    assert oracle_subgoal(world, np.array([1, 1]), np.array([7, 7]), 4).tolist() == [4, 2]
    assert oracle_subgoal(world, np.array([1, 1]), np.array([2, 2]), 4).tolist() == [2, 2]
    o = rooms.room_origin(3)
    assert (oracle_subgoal(world, np.array([1, 1]) + o, np.array([7, 7]) + o, 4) - o).tolist() == [4, 2]

    class Constructed:
        """φ(s, w) = w − s; the low actor returns its input's last two entries / 10 and records its width."""

        def __init__(self):
            self.widths = []

        def goal_rep(self, s, w):
            return w - s

        def low_actor(self, x):
            self.widths.append(x.shape[-1])
            return x[..., -2:] / 10.0

    for phi_only, width in ((False, 4), (True, 2)):
        agent = Constructed()
        action = oracle_subgoal_policy(agent, world, 4, phi_only)(np.array([1, 1]), np.array([7, 7]))
        assert action == pytest.approx([0.3, 0.1]) and agent.widths == [width]  # w − s = (4, 2) − (1, 1)


@pytest.mark.slow
def test_probe_rooms_seeds_variant_and_intervals(tmp_path, capsys):
    """Two seeds, both readings (paper-faithful and φ-only actors): every arm is trained and measured per
    seed; the summary's mean and 95 % t interval are those of the per-seed values (recomputed here with
    scipy.stats.t); floors sit beside the arms; the paired hiql+carl − hiql difference is per seed."""
    from scipy import stats

    rc = main(["rooms", "--steps", "4", "--batch-size", "16", "--seeds", "0,1", "--actor-inputs", "both",
               "--out", str(tmp_path), "--no-progress"])
    out = capsys.readouterr().out
    assert rc == 0 and "floor: greedy" in out and "verdict" not in out  # R1's reading is its reader's
    s = json.loads((tmp_path / "rooms5" / "rooms-summary-both.json").read_text())
    assert set(s["arms"]) == {"hiql", "hiql+carl", "hiql-phi", "hiql+carl-phi"} and s["seeds"] == [0, 1]
    seeds = [json.loads((tmp_path / "rooms5" / f"rooms-seed{k}.json").read_text()) for k in (0, 1)]
    for arm in s["arms"]:
        vals = [r["arms"][arm]["held_out_success"] for r in seeds]
        entry = s["arms"][arm]["held_out_success"]
        half = stats.t.ppf(0.975, 1) * np.std(vals, ddof=1) / np.sqrt(2)
        assert entry["mean"] == pytest.approx(np.mean(vals))
        assert entry["ci95"] == pytest.approx([np.mean(vals) - half, np.mean(vals) + half])
        assert 0.0 <= s["arms"][arm]["oracle_held_out_success"]["mean"] <= 1.0
        assert -1.0 <= s["arms"][arm]["invariance_cos"]["mean"] <= 1.0
    assert seeds[0]["arms"]["hiql-phi"]["actor_inputs"] == "phi" and seeds[0]["arms"]["hiql"]["actor_inputs"] == "state"
    cfg = json.loads((tmp_path / "rooms5" / "hiql+carl-phi" / "seed1" / "config.json").read_text())
    assert cfg["actor_inputs"] == "phi" and cfg["agent"] == "hiql+carl" and cfg["seed"] == 1
    d = s["paired"]["hiql+carl - hiql"]["held_out_success"]["per_seed"]
    assert d == pytest.approx({str(k): seeds[k]["arms"]["hiql+carl"]["held_out_success"]
                               - seeds[k]["arms"]["hiql"]["held_out_success"] for k in (0, 1)})
    assert s["floors"]["greedy"]["mean"] == pytest.approx(0.4) and s["floors"]["constant +x"]["ci95"] == [0.2, 0.2]
    assert "verdicts" not in s and s["rules"]["decision"] == "studies/r1-rooms/rule.py"
    from PIL import Image

    with Image.open(tmp_path / "rooms5" / "rooms-summary-both.png") as png:
        assert png.size[0] == 1100 and png.size[1] >= 300
    assert "rooms-summary-both.png" in out


def test_rooms_figure_per_room_means():
    """The figure's per-room grid is the mean over seeds of each arm's success in each room (hand-computed)."""
    from viz.rooms_plot import _floor_lines, per_room_means

    def rec(a, b):
        return {"arms": {"x": {"rooms": [{"room": 0, "success": a}, {"room": 1, "success": b}]}}}

    rooms_ids, grid = per_room_means({0: rec(1.0, 0.2), 1: rec(0.6, 0.4)}, ["x"])
    assert rooms_ids == [0, 1] and np.allclose(grid, [[0.8, 0.3]])
    floors = {"greedy": {"mean": 0.4}, "constant +x": {"mean": 0.2}, "constant -x": {"mean": 0.0},
              "random": {"mean": 0.1}}
    assert [(label, v) for label, v, _c, _s in _floor_lines(floors)] == [
        ("floor: greedy", 0.4), ("floor: random", 0.1), ("floor: best constant +x", 0.2)]


def test_probe_rooms_bad_inputs(tmp_path, capsys):
    """--seed with --seeds, φ inputs for an HGCBC agent and an unknown agent: exit 2, one line, nothing written."""
    base = ["rooms", "--steps", "2", "--out", str(tmp_path), "--no-progress"]
    assert main(base + ["--seed", "0", "--seeds", "0-1"]) == 2
    assert "not both" in capsys.readouterr().err
    assert main(base + ["--agents", "hgcbc", "--actor-inputs", "phi"]) == 2
    assert "needs HIQL agents" in capsys.readouterr().err
    assert main(base + ["--agents", "nonesuch"]) == 2
    assert "unknown agent 'nonesuch'" in capsys.readouterr().err
    assert not (tmp_path / "rooms5").exists()
