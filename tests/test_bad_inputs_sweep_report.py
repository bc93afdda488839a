"""Bad input, class: Ray and process hygiene, the sweep's working directory, --serve ports, report escaping and
malformed trials, misleading messages (issue 30 §3 and §5). Rows as in tests/test_bad_inputs.py: exit 2, one
stderr line naming the problem, no traceback, the bytes already there unchanged."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from test_bad_inputs import _wait_for, arrays, refused, snapshot

from probe.cli.main import main

LOOPBACK = {"0100007F", "0000000000000000FFFF00000100007F", "00000000000000000000000001000000"}


def _tree(pid: int) -> list[int]:
    """``pid`` and its descendants (from /proc's parent links)."""
    children: dict[int, list[int]] = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        children.setdefault(int(fields[1]), []).append(int(stat.parent.name))
    out, todo = [], [pid]
    while todo:
        p = todo.pop()
        out.append(p)
        todo += children.get(p, [])
    return out


def _listening(pids: list[int]) -> list[tuple[int, str]]:
    """(pid, hex local address) of every TCP socket in LISTEN state that one of ``pids`` holds."""
    owner = {}
    for pid in pids:
        try:
            for fd in Path(f"/proc/{pid}/fd").iterdir():
                target = os.readlink(fd)
                if target.startswith("socket:["):
                    owner[target[8:-1]] = pid
        except OSError:
            continue
    out = []
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        for line in Path(table).read_text().splitlines()[1:]:
            cols = line.split()
            if cols[3] == "0A" and cols[9] in owner:  # 0A: LISTEN
                out.append((owner[cols[9]], cols[1].split(":")[0]))
    return out


def _alive(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def _name(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()[:80]
    except OSError:
        return "?"


def _method_spec(tmp_path: Path, dataset: Path, out: Path, seeds: str = "0-1") -> Path:
    path = tmp_path / "spec.toml"
    path.write_text(f'name = "hygiene"\nkind = "method"\nenv = "pointmaze"\ndataset = "{dataset}"\n'
                    f'seeds = "{seeds}"\nsteps = 20\nbatch_size = 16\neval_every = 0\nout = "{out}"\n'
                    'methods = ["carl"]\n')
    return path


# ---------------------------------------------------------------- Ray: loopback, reaping, working directory

@pytest.mark.slow
def test_local_sweep_listens_on_loopback_trains_from_a_clones_parent_and_dies_whole(tmp_path, tiny_pointmaze):
    """From a folder holding a directory named ``probe`` (a clone's parent), the first trial finishes; no port of
    the sweep's process tree listens beyond loopback; after SIGKILL of the sweep none of its processes (Ray's
    dashboard and runtime-env agents included) outlives it by more than a few seconds."""
    parent = tmp_path / "parent"
    (parent / "probe").mkdir(parents=True)
    out = tmp_path / "runs"
    spec = _method_spec(tmp_path, tiny_pointmaze, out, seeds="0-3")
    env = dict(os.environ, OMP_NUM_THREADS="1", PYTHONPATH="")
    probe = str(Path(sys.executable).parent / "probe")  # the console script: `python -m` would import ./probe
    proc = subprocess.Popen([probe, "sweep", str(spec), "--workers", "1", "--no-progress"],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=parent, env=env,
                            start_new_session=True)
    first = out / "pointmaze-medium-navigate-v0" / "carl" / "seed0" / "trial.json"
    seen: set[tuple[int, str]] = set()
    pids: set[int] = set()
    try:
        def progressed():
            time.sleep(0.2)  # _wait_for polls every 20 ms; a /proc scan that often would take a core
            tree = _tree(proc.pid)
            pids.update(tree)
            seen.update(_listening(tree))
            return first.exists() or proc.poll() is not None

        assert _wait_for(progressed, 300), "no trial finished in 300 s"
        assert proc.poll() is None, proc.communicate()[0][-3000:]
        assert json.loads(first.read_text())["status"] == "done"
        tree = _tree(proc.pid)
        pids.update(tree)
        seen.update(_listening(tree))
        names = {_name(p) for p in pids}
        assert any("RuntimeEnvAgent" in n for n in names) and any("raylet" in n for n in names), names
        assert seen, "no listening socket found in the sweep's tree"
        wide = {(_name(p), a) for p, a in seen if a not in LOOPBACK}
        assert not wide, wide
        proc.kill()
        proc.wait()
        left = [p for p in pids if p != proc.pid]
        assert _wait_for(lambda: not any(_alive(p) for p in left), 15), [_name(p) for p in left if _alive(p)]
    finally:
        if proc.poll() is None:
            proc.kill()
        for p in pids:
            if p != proc.pid and _alive(p):
                os.kill(p, signal.SIGKILL)


# ---------------------------------------------------------------- --serve PORT

@pytest.fixture
def taken_port():
    """A port on 127.0.0.1 that another socket listens on."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        s.listen(1)
        yield s.getsockname()[1]


def test_serve_on_a_taken_port_is_refused_before_any_work(capsys, tmp_path, taken_port):
    """``probe neighbours --serve PORT`` with PORT taken: exit 2 before embedding (viser used to move to PORT+1
    while the message named PORT)."""
    dest = tmp_path / "dest"
    dest.mkdir()
    (dest / "keep.txt").write_text("there before")
    refused(capsys, ["neighbours", "--reference", "backward-walk", "--serve", str(taken_port), "--dest", str(dest),
                     "--no-progress"], f"port {taken_port} on 127.0.0.1 is taken", dest)


def _cheap_scene(monkeypatch, frames: list):
    """serve_scene's heavy parts (MuJoCo kinematics, the humanoid meshes) replaced; ``frames`` collects each
    frame pushed."""
    from viz import viser_scene

    monkeypatch.setattr(viser_scene, "HumanoidKinematics", lambda model: None)
    monkeypatch.setattr(viser_scene, "build_scene", lambda scene, groups, kin: ([], 5))
    monkeypatch.setattr(viser_scene, "frame_camera", lambda server, groups: None)
    monkeypatch.setattr(viser_scene, "set_frame", lambda sections, t: frames.append(t))
    return viser_scene, [{"name": "carl", "humanoids": [{"info": None}]}]


def test_serve_scene_refuses_a_taken_port_and_names_the_real_one(monkeypatch, taken_port):
    """The race after the CLI's check: serve_scene itself refuses a port viser could not bind; with port 0 the
    line it logs names the port bound, not 0."""
    from probe.core.errors import ProbeError

    viser_scene, groups = _cheap_scene(monkeypatch, [])
    with pytest.raises(ProbeError, match=f"port {taken_port} on 127.0.0.1 is taken"):
        viser_scene.serve_scene(groups, 0.01, model=None, port=taken_port, seconds=0.1, log=lambda line: None)
    lines: list[str] = []
    viser_scene.serve_scene(groups, 0.01, model=None, port=0, seconds=0.1, log=lines.append)
    assert len(lines) == 1 and ":0 " not in lines[0] and lines[0].startswith("serving the scene on http://127.0.0.1:")
    int(lines[0].split("127.0.0.1:")[1].split()[0])


def test_serve_scene_pushes_no_frames_while_no_client_is_connected(monkeypatch):
    """With nobody connected the loop only looks for a client every IDLE_POLL_S (it used to pose and send every
    frame, half a core); one frame per dt once a client is there."""
    frames: list = []
    viser_scene, groups = _cheap_scene(monkeypatch, frames)
    t0 = time.process_time()
    viser_scene.serve_scene(groups, 0.001, model=None, port=0, seconds=1.5, log=lambda line: None)
    assert frames == []
    assert time.process_time() - t0 < 0.5


# ---------------------------------------------------------------- probe report: names and malformed trials

def _trial(root: Path, arm: str, seed: int, record: dict | list | str | None = None, success=0.5, step=20) -> Path:
    """A finished trial as the sweep writes it (trial.json and one eval_step file); ``record`` replaces the
    trial.json (a str is written as is), ``success``/``step`` go into the evaluation."""
    d = root / arm.replace("/", "_").replace("\n", "_")[:50] / f"seed{seed}"
    d.mkdir(parents=True)
    rec = {"status": "done", "arm": arm, "seed": seed, "steps": 20, "batch_size": 16, "train_wall_s": 1.0,
           "machine": "cpu"} if record is None else record
    (d / "trial.json").write_text(rec if isinstance(rec, str) else json.dumps(rec))
    row = {"step": step, "overall_success": success, "tasks": [{"task_id": 1, "success": success}], "wall_s": 0.1}
    (d / "eval_step20.json").write_text(json.dumps(row))
    return d


def test_report_escapes_arm_and_machine_names(capsys, tmp_path):
    """Arm and machine names with a newline, HTML and table pipes stay on their row as literal text."""
    arm = "evil\n<script>alert(1)</script>|x"
    for seed in (0, 1):
        _trial(tmp_path / "t", arm, seed, record={"status": "done", "arm": arm, "seed": seed, "steps": 20,
                                                  "batch_size": 16, "train_wall_s": 1.0,
                                                  "machine": "box\n# <b>owned</b>"})
    _trial(tmp_path / "t", "plain", 0)
    assert main(["report", str(tmp_path / "t"), "--dest", str(tmp_path / "out")]) == 0
    text = (tmp_path / "out" / "report.md").read_text()
    assert "<script>" not in text and "<b>" not in text and "\n# <b>" not in text
    rows = [line for line in text.splitlines() if line.startswith("| evil")]
    assert rows and all(line.count(" | ") == 3 for line in rows[:1]), rows
    assert "evil\\n" in rows[0] and "\\|x" in rows[0]
    assert "box\\n" in text
    assert not [line for line in text.splitlines() if line.startswith("# ") and "owned" in line]


MALFORMED = {
    "trial.json a list": dict(record=[1, 2]),
    "seed 'abc'": dict(record={"status": "done", "arm": "carl", "seed": "abc"}),
    "success 'x'": dict(success="x"),
    "step 1e30": dict(step=1e30),
    "step 10**30": dict(step=10**30),
    "deep nesting": dict(record="[" * 100_000 + "]" * 100_000),
    "success 7": dict(success=7),
    "success NaN": dict(success=float("nan")),
    "not JSON": dict(record="{\"arm\": "),
}


@pytest.mark.parametrize("case", list(MALFORMED))
def test_report_leaves_out_a_malformed_trial_with_one_warning(capsys, tmp_path, case):
    """One malformed trial beside good ones: exit 0, one warning line naming its file, the report counts it."""
    for seed in (0, 1):
        _trial(tmp_path / "t", "carl", seed)
    bad = _trial(tmp_path / "t", "hiql", 3, **MALFORMED[case])
    before = snapshot(bad)
    capsys.readouterr()
    assert main(["report", str(tmp_path / "t"), "--dest", str(tmp_path / "out")]) == 0
    err = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert len(err) == 1 and "Traceback" not in err[0] and str(bad) in err[0] and "warning" in err[0], err
    rep = json.loads((tmp_path / "out" / "report.json").read_text())
    assert len(rep["skipped"]) == 1 and rep["seeds"] == {"carl": [0, 1]}
    assert "Left out: 1 malformed trial" in (tmp_path / "out" / "report.md").read_text()
    assert snapshot(bad) == before


def test_report_with_only_malformed_trials_is_refused_in_one_line(capsys, tmp_path):
    """Nothing left to report: exit 2, one line that counts what was left out."""
    _trial(tmp_path / "t", "carl", 0, success="x")
    _trial(tmp_path / "t", "carl", 1, record=[1])
    refused(capsys, ["report", str(tmp_path / "t")], "2 left out as malformed", tmp_path / "t")


# ---------------------------------------------------------------- paths: empty --out, over-long components

LONG = "a" * 300  # one path component over the 255 bytes every Linux file system allows


@pytest.mark.parametrize("argv", [
    ["report", "{tmp}", "--dest", ""],
    ["train-ablations", "--out", "", "--steps", "1"],
    ["umap", "--out", " "],
    ["data", "generate", "pointmaze", "--out", ""],
    ["report", ""],
], ids=["report --dest ''", "train-ablations --out ''", "umap --out ' '", "data generate --out ''", "report ''"])
def test_empty_output_directory_is_refused(capsys, tmp_path, argv):
    """An empty --out/--dest (or report's DIR) used to mean the current directory, silently."""
    refused(capsys, [a.replace("{tmp}", str(tmp_path)) for a in argv], "an empty path", tmp_path)


def test_spec_with_an_empty_out_is_refused(capsys, tmp_path):
    """A spec's ``out = ""`` used to mean the current directory (and a dry run began generating the default)."""
    spec = tmp_path / "s.toml"
    spec.write_text('name = "s"\nkind = "method"\nsteps = 10\nout = ""\nmethods = ["carl"]\n')
    refused(capsys, ["sweep", str(spec), "--dry-run"], "spec out must name a directory", tmp_path)


@pytest.mark.parametrize("argv", [
    ["data", "info", "{tmp}/{long}.npz"],
    ["report", "{tmp}/{long}"],
    ["report", "{tmp}", "--dest", "{tmp}/{long}"],
    ["train-ablations", "--out", "{tmp}/{long}", "--steps", "1"],
    ["eval", "{tmp}/{long}"],
    ["sweep", "{tmp}/{long}.toml"],
    ["umap", "--out", "{tmp}/{long}"],
    ["train", "--agent", "hiql", "--dataset", "{tmp}/{long}.npz"],
], ids=lambda argv: " ".join(argv[:2]))
def test_path_component_over_255_bytes_is_one_line(capsys, tmp_path, argv):
    """ENAMETOOLONG from any stat or open of a path the user gave: one line naming the component, not a traceback."""
    (tmp_path / "keep.txt").write_text("there before")
    line = refused(capsys, [a.replace("{tmp}", str(tmp_path)).replace("{long}", LONG) for a in argv],
                   "longer than the file system allows", tmp_path)
    assert "300 bytes" in line or "304 bytes" in line or "305 bytes" in line, line


# ---------------------------------------------------------------- messages that misled

def test_data_info_of_a_dataset_probe_cannot_generate_does_not_suggest_generating_it(capsys, tmp_path, monkeypatch):
    """``data info antmaze`` (not on disk) suggested `probe data generate antmaze`, which probe cannot do."""
    monkeypatch.setenv("PROBE_DATA", str(tmp_path))
    monkeypatch.setenv("HOME", str(tmp_path))
    line = refused(capsys, ["data", "info", "antmaze"], "probe cannot generate it", tmp_path)
    assert "data generate" not in line
    line = refused(capsys, ["data", "info", "pointmaze"], "run `probe data generate pointmaze-medium-navigate-v0`",
                   tmp_path)


def test_replay_with_a_non_integer_index_names_the_segment(capsys, tmp_path):
    """``replay index:abc`` blamed --reference, an option replay does not have."""
    line = refused(capsys, ["replay", "index:abc", "--out", str(tmp_path)], "the segment index:T needs an integer T",
                   tmp_path)
    assert "--reference" not in line


def test_sweep_spec_that_is_a_directory_is_named_so(capsys, tmp_path):
    """A directory was reported 'sweep spec not found'."""
    refused(capsys, ["sweep", str(tmp_path)], "is a directory; give the spec file in it", tmp_path)


def _dataset(d: Path, n: int, name: str = "mine", meta: dict | None = None) -> Path:
    """A pointmaze-shaped train file of ``n`` rows (val file beside it) and, if given, its probe metadata."""
    d.mkdir(parents=True, exist_ok=True)
    a = arrays(n) if n else {k: v[:0] for k, v in arrays(2).items()}
    np.savez(d / f"{name}.npz", **a)
    np.savez(d / f"{name}-val.npz", **a)
    if meta is not None:
        (d / f"{name}.meta.json").write_text(json.dumps(meta))
    return d / f"{name}.npz"


def test_filter_of_a_file_without_trajectories_does_not_ask_for_fewer(capsys, tmp_path):
    """0 trajectories said '--trajectories must be fewer, got 1'."""
    data = _dataset(tmp_path / "d", 0)
    line = refused(capsys, ["data", "filter", "--dataset", str(data), "--trajectories", "1", "--out",
                            str(tmp_path / "out")], "has 0 trajectories", tmp_path)
    assert "fewer" not in line


@pytest.mark.parametrize("command", [["train-ablations", "--methods", "carl", "--steps", "1", "--batch-size", "8"],
                                     ["data", "filter", "--trajectories", "1"]], ids=["train-ablations", "filter"])
def test_base_name_of_another_family_is_refused(capsys, tmp_path, command):
    """A meta.json base_name naming humanoidmaze beside pointmaze data silently trained the humanoid config."""
    data = _dataset(tmp_path / "d", 40, meta={"base_name": "humanoidmaze-medium-navigate-v0"})
    refused(capsys, [*command, "--dataset", str(data), "--out", str(tmp_path / "out")],
            "base_name 'humanoidmaze-medium-navigate-v0' does not match the data", tmp_path / "d")


# ---------------------------------------------------------------- sweep --address

@pytest.mark.parametrize("address, expect", [
    ("nohost", "--address must be 'auto' or HOST:PORT"),
    ("127.0.0.1:notaport", "--address must be 'auto' or HOST:PORT"),
    ("127.0.0.1:1", "no Ray cluster answers there"),
    ("192.0.2.1:6379", "no Ray cluster answers there"),  # TEST-NET-1: never routed, so a connect times out
])
def test_sweep_address_nothing_answers_at_is_one_line_within_seconds(capsys, tmp_path, tiny_pointmaze, address,
                                                                     expect):
    """An invalid or unreachable --address used to retry for 150 s or trace back."""
    out = tmp_path / "runs"
    spec = _method_spec(tmp_path, tiny_pointmaze, out, seeds="0")
    (tmp_path / "keep.txt").write_text("there before")
    t0 = time.monotonic()
    refused(capsys, ["sweep", str(spec), "--address", address, "--no-progress"], expect, tmp_path)
    assert time.monotonic() - t0 < 20
    assert not out.exists()


def test_sweep_address_where_something_else_listens_is_one_line(capsys, tmp_path, tiny_pointmaze):
    """A port that answers, but not with gRPC (here an HTTP/1 server's 400): Ray retried it for minutes."""
    import threading

    server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    server.bind(("127.0.0.1", 0))
    server.listen(4)

    def answer():
        with server:
            conn, _ = server.accept()
            with conn:
                conn.sendall(b"HTTP/1.1 400 Bad Request\r\n\r\n")

    threading.Thread(target=answer, daemon=True).start()
    spec = _method_spec(tmp_path, tiny_pointmaze, tmp_path / "runs", seeds="0")
    t0 = time.monotonic()
    refused(capsys, ["sweep", str(spec), "--address", f"127.0.0.1:{server.getsockname()[1]}", "--no-progress"],
            "not a Ray cluster's head", tmp_path)
    assert time.monotonic() - t0 < 20
