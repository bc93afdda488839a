"""Five rooms: identical up to translation, disconnected; the generator's data; a tiny probe rooms run."""

import json

import numpy as np
import pytest

from probe import rooms
from probe.cli import main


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
    data = rooms.generate(world, [0, 3], episodes_per_room=2, episode_steps=50, seed=0)
    assert data["observations"].shape == (2 * 2 * 51, 2) and data["terminals"].sum() == 4
    room = np.array([world.room_of(xy) for xy in data["observations"]])
    assert set(room[:102]) == {0} and set(room[102:]) == {3}
    assert all((int(x), int(y)) in world.free for x, y in data["observations"])
    steps = np.abs(np.diff(data["observations"], axis=0)).sum(1)[data["valids"][:-1] > 0]
    assert set(np.unique(steps)) <= {0.0, 1.0}  # one cell or a wall bump per step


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
    from probe import rooms

    world = rooms.Rooms(5)
    floors = rooms.floors(world, [1, 2, 3, 4])
    assert floors["constant +x"]["success"] == pytest.approx(0.2)
    assert floors["constant -y"]["success"] == pytest.approx(0.2)
    assert floors["constant -x"]["success"] == 0.0 and floors["constant +y"]["success"] == 0.0
    assert floors["greedy"]["success"] == pytest.approx(0.4)  # tasks 3 and 4: straight lines
    assert floors["constant +x"]["solved"] == 0 and floors["greedy"]["rooms"] == 4
    assert 0.0 <= floors["random"]["success"] <= 1.0
