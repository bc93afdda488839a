"""``probe replay index:T``: replay one k-step segment, centred at its start, as rerun, viser
and mp4 (the way ``probe neighbours`` shows its matches); :func:`probe.analysis.neighbours.replay.replay_segment`."""

from __future__ import annotations

from probe.cli.commands._common import add_data_options, add_run_options, capped, port, positive_float

NAME = "replay"
HELP = "replay one segment (index:T) as a centred humanoid: .rrd, .viser/.html and .mp4"


def configure(p) -> None:
    """Options of replay."""
    add_data_options(p, default_env="humanoidmaze")
    p.add_argument("segment", metavar="index:T", help="the segment starting at dataset index T")
    p.add_argument("--k", type=capped("k"), default=None, help="segment length in steps (default: the env family's k)")
    p.add_argument("--no-video", action="store_true", help="skip the mp4 render (an earlier run's mp4/png are removed)")
    p.add_argument("--fps", type=positive_float, default=None, help="mp4 frame rate (default: real time, 1/dt)")
    add_run_options(p)


def run(args) -> int:
    """Write the replay files and print the segment's labels."""
    from probe.analysis.neighbours.replay import replay_segment
    from probe.core.runtime import Runtime

    r = replay_segment(args.segment, env=args.env, dataset=args.dataset, k=args.k, out=args.out,
                       video=not args.no_video, fps=args.fps,
                       runtime=Runtime(args.device, progress=not args.no_progress))
    d = r["dataset"]
    print(f"dataset {d['name']} ({d['source']}): {d['steps']} steps from {d['path']}")
    loc = r["where"]
    print(f"segment index:{r['t']}: trajectory {loc['trajectory']}, step {loc['step_in_trajectory']}, start (x, y) = "
          f"{tuple(loc['start_xy'])}, {r['states']} states"
          f"{' (truncated at the trajectory end)' if r['truncated'] else ''}; "
          f"labels: {', '.join(r['labels']) or 'none'}; "
          f"scores: {r['scores']}")
    print("\nwrote:")
    for v in r["written"].values():
        print(f"  {v['path']}")
    print("timings (s): " + ", ".join(f"{k2} {v}" for k2, v in r["timings_s"].items()))
    return 0


class View:
    """``probe view FILE``: serve a recording (.rrd, .html, .viser) on 127.0.0.1 with
    ``Access-Control-Allow-Origin: *`` and print the URL to open (:func:`viz.serve.serve_recording`)."""

    NAME = "view"
    HELP = ("serve a recording (.rrd with rerun's web viewer, viser's .html or .viser) on 127.0.0.1 and print "
            "the URL to open; Ctrl-C (or SIGTERM) stops, and rerun's viewer stops with it")

    @staticmethod
    def configure(p) -> None:
        """Options of view."""
        p.add_argument("file", help="a .rrd, .html or .viser file probe wrote")
        p.add_argument("--port", type=port, default=8000, help="port of the file server on 127.0.0.1")
        p.add_argument("--viewer-port", type=port, default=9090,
                       help="port of rerun's web viewer on 127.0.0.1 (for an .rrd)")

    @staticmethod
    def run(args) -> int:
        """Serve until Ctrl-C (exit 0), or SIGTERM / SIGHUP (exit 128 + the signal's number, as a shell reports
        a process it ended); the servers are stopped either way."""
        import signal

        from viz.serve import serve_recording

        stopped_by = serve_recording(args.file, port=args.port, viewer_port=args.viewer_port)["stopped_by"]
        return 128 + int(signal.Signals[stopped_by]) if stopped_by.startswith("SIG") else 0


ALSO = (View,)  # further commands this module defines (probe.cli.main registers them beside replay)
