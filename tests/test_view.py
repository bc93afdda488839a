"""``probe view FILE``: a real server on 127.0.0.1 serves the recording's bytes with
``Access-Control-Allow-Origin: *`` and stops; bad files are one line and exit 2."""

from __future__ import annotations

import threading
import time
import urllib.error
import urllib.request

import pytest

from probe.cli.main import main
from viz.serve import file_server, free_port, serve_recording

RRD = b"RRF2" + bytes(range(256)) * 40  # a file with rerun's header; the server does not parse past it


def _get(url: str):
    with urllib.request.urlopen(url, timeout=10) as r:
        return r.status, dict(r.headers), r.read()


def test_file_server_sends_the_bytes_with_cors_and_stops(tmp_path):
    """GET /<name> returns the file's bytes with the CORS header; any other path is 404; after
    shutdown nothing answers on the port."""
    path = tmp_path / "neighbours.rrd"
    path.write_bytes(RRD)
    server = file_server(path, 0)
    host, port = server.server_address
    assert host == "127.0.0.1"
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        status, headers, body = _get(f"http://127.0.0.1:{port}/neighbours.rrd")
        assert status == 200 and body == RRD and headers["Access-Control-Allow-Origin"] == "*"
        assert int(headers["Content-Length"]) == len(RRD)
        with pytest.raises(urllib.error.HTTPError) as err:
            _get(f"http://127.0.0.1:{port}/../secret")
        assert err.value.code == 404
    finally:
        server.shutdown()
        server.server_close()
        thread.join(timeout=5)
    with pytest.raises(urllib.error.URLError):
        _get(f"http://127.0.0.1:{port}/neighbours.rrd")


def test_serve_recording_prints_the_url_and_serves_until_its_time(tmp_path):
    """serve_recording (the command's library call) serves an .html on the port it names, logs the URL
    to open, and returns when its time is up."""
    path = tmp_path / "neighbours.html"
    path.write_text("<html>scene</html>")
    port, lines, out = free_port(), [], {}
    thread = threading.Thread(target=lambda: out.update(serve_recording(path, port, seconds=3, log=lines.append)))
    thread.start()
    deadline = time.monotonic() + 5
    while not lines and time.monotonic() < deadline:
        time.sleep(0.05)
    status, headers, body = _get(f"http://127.0.0.1:{port}/neighbours.html")
    assert body == b"<html>scene</html>" and headers["Access-Control-Allow-Origin"] == "*"
    thread.join(timeout=10)
    assert not thread.is_alive() and out["url"] == f"http://127.0.0.1:{port}/neighbours.html"
    assert any(line == f"open {out['url']}" for line in lines)


@pytest.mark.slow
def test_rrd_opens_in_rerun_web_viewer_served_locally(tmp_path):
    """For an .rrd, rerun's own web viewer is served on 127.0.0.1 (no network) and the URL opens it on
    the served file (``?url=``)."""
    path = tmp_path / "x.rrd"
    path.write_bytes(RRD)
    port, viewer, lines, out = free_port(), free_port(), [], {}
    thread = threading.Thread(target=lambda: out.update(serve_recording(path, port, viewer, seconds=6,
                                                                        log=lines.append)))
    thread.start()
    deadline = time.monotonic() + 5
    while not lines and time.monotonic() < deadline:
        time.sleep(0.05)
    status, _, page = _get(f"http://127.0.0.1:{viewer}/")
    assert status == 200 and b"Rerun" in page
    thread.join(timeout=20)
    assert out["url"] == (f"http://127.0.0.1:{viewer}/?url=http%3A%2F%2F127.0.0.1%3A{port}%2Fx.rrd")


@pytest.mark.parametrize("name, content, expect", [
    ("missing.rrd", None, "no such file"),
    ("notes.rrd", b"not a recording", "not a rerun recording"),
    ("table.csv", b"a,b\n", "not a recording probe writes"),
])
def test_bad_files_are_one_line_and_exit_2(tmp_path, capsys, name, content, expect):
    path = tmp_path / name
    if content is not None:
        path.write_bytes(content)
    assert main(["view", str(path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and expect in err[0] and err[0].startswith("probe: error:")
