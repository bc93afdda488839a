"""``probe export`` and ``probe inputs``: a probe-trained φ out to other tools, and the inputs of the embeddings route.

``probe export RUN --format onnx|pt2 --out FILE`` calls
:func:`probe.analysis.encoders.export.export_run`. ``probe inputs umap|neighbours ... --out FILE``
calls :func:`probe.analysis.umap.inputs.write_inputs` or
:func:`probe.analysis.neighbours.find.write_inputs`: the (s, g) rows that command embeds, for a
user to embed in their own code and hand back as ``--encoder NAME=embeddings.npz``. This module
holds two commands: ``export`` (``NAME``, ``configure``, ``run``) and ``inputs`` (in :data:`ALSO`), both
registered by :func:`probe.cli.main.build_parser`.
"""

from __future__ import annotations

from types import SimpleNamespace

from probe.cli.commands._common import add_data_options, capped, parse_list, seed, writable_dir
from probe.cli.option_types import name_list, named_path

# The library is imported inside the functions below, not here: probe --help imports every command module,
# and the library loads torch, scikit-learn, umap, rerun or MuJoCo.

EXPORT_HELP = "export a probe-trained phi(s, g) as ONNX or a torch.export .pt2 (inputs s, g; dynamic batch)"
INPUTS_HELP = ("write the (s, g) pairs probe umap or probe neighbours embeds (inputs.npz), for embedding them in "
               "your own code (the embeddings route of --encoder)")


def add_force_option(p) -> None:
    """``--force`` of ``probe export`` and ``probe inputs`` (:func:`probe.analysis.encoders.export.check_out`)."""
    p.add_argument("--force", action="store_true",
                   help="replace a file already at --out, or write inside a run directory (a directory holding "
                        "checkpoint.pt or metrics.jsonl, or below one); without it both are refused. A run's own "
                        "files (checkpoint.pt, config.json, metrics.jsonl, .lock, embeddings.npy/.json) are never "
                        "replaced")


def configure_export(p) -> None:
    """Options of ``probe export``."""
    p.add_argument("run", metavar="RUN", type=named_path, help="a run directory (<out>/<dataset>/<method>/seed<S>)")
    p.add_argument("--format", required=True, choices=["onnx", "pt2"], help="ONNX (onnxruntime, jax2onnx's format) "
                   "or a torch.export program (torch.export.load)")
    p.add_argument("--out", required=True, metavar="FILE", type=named_path,
                   help="the file to write: a new file outside the run directory unless --force")
    add_force_option(p)


def run_export(args) -> int:
    """Export the run's φ; print what was written and how it was checked."""
    from probe.analysis.encoders.export import export_run

    r = export_run(args.run, args.format, args.out, force=args.force)
    dims = ", ".join(["N", *map(str, r["input_shape"])])
    print(f"wrote {r['path']} ({r['format']}, sha256 {r['sha256']}): phi(s, g) of {r['method']} at step {r['step']}, "
          f"inputs s, g {r['input_dtype']} [{dims}], output [N, {r['rep_dim']}]")
    print(f"checked: read back through probe's loader, max |difference| to the run's own phi on {r['check_rows']} "
          f"pairs {r['max_abs_diff']:.3g}")
    return 0


def configure_inputs(p) -> None:
    """Options of ``probe inputs``: the analysis, then the options of that analysis that change its inputs."""
    p.add_argument("analysis", choices=["umap", "neighbours"], help="whose inputs to write")
    add_data_options(p, default_env=None)
    p.add_argument("--out", required=True, metavar="FILE", type=named_path,
                   help="the inputs file to write (.npz): a new file outside any run directory unless --force")
    add_force_option(p)
    p.add_argument("--runs", default="runs", metavar="DIR", type=writable_dir,
                   help="runs directory (the --out of probe umap / neighbours), where k is read from")
    p.add_argument("--methods", default=None, type=name_list("method"),
                   help="as the analysis' --methods: the runs whose k is used (neighbours default: carl,random)")
    p.add_argument("--k", type=capped("k"), default=None, help="segment horizon (default: the runs' k, as the "
                   "analysis takes it)")
    p.add_argument("--seed", type=seed, default=0, help="as the analysis' --seed (umap: the probe sampling; "
                   "neighbours: the runs' seed)")
    p.add_argument("--probe", default=None, choices=["dataset", "fixed", "both"],
                   help="umap: which probe set(s) (default: both; the dataset probe on a visual maze)")
    p.add_argument("--per-direction", type=capped("per_direction"), default=500,
                   help="umap: probe pairs per cardinal direction")
    p.add_argument("--run-seeds", default=None, metavar="LIST", help="umap: training seeds whose runs give k")


def run_inputs(args) -> int:
    """Write the inputs file; print its sha256 and what to save beside the embeddings."""
    from probe.analysis.encoders.export import check_out

    check_out(args.out, args.force)  # before any dataset is read: nothing is computed for a refused --out
    methods = parse_list(args.methods, "method") if args.methods else None
    if args.analysis == "umap":
        from probe.analysis.umap.inputs import write_inputs
        from probe.analysis.umap.options import UmapOptions
        from probe.experiments.sweep_spec import parse_seeds

        env = args.env or "pointmaze"
        r = write_inputs(args.out, UmapOptions(
            env=env, dataset=args.dataset, out=args.runs, methods=methods, probe=args.probe,
            per_direction=args.per_direction, seed=args.seed, k=args.k,
            run_seeds=list(parse_seeds(args.run_seeds)) if args.run_seeds else None))
    else:
        from probe.analysis.neighbours.find import write_inputs

        env = args.env or "humanoidmaze"
        r = write_inputs(args.out, env=env, dataset=args.dataset, out=args.runs,
                         methods=methods or ["carl", "random"], seed=args.seed, k=args.k)
    from probe.analysis.encoders.inputs import stored_layout

    rows = ", ".join(f"{name} {n}" for name, n in r["rows"].items())
    dtype, shape = stored_layout(r["path"])
    print(f"wrote {r['path']}: {sum(r['rows'].values())} (s, g) pairs ({rows}) of {r['dataset']}, k = {r['k']}, "
          f"s and g {dtype} [{', '.join(['N', *map(str, shape[1:])])}]")
    print(f"sha256 {r['sha256']}")
    print("embed row i of s and g to row i of `embeddings` ([N, d] float32) and save "
          f"np.savez('embeddings.npz', embeddings=emb, inputs_sha256='{r['sha256']}'); then "
          f"probe {args.analysis} ... --encoder NAME=embeddings.npz with the same options")
    return 0


NAME, HELP, configure, run = "export", EXPORT_HELP, configure_export, run_export
ALSO = (SimpleNamespace(NAME="inputs", HELP=INPUTS_HELP, configure=configure_inputs, run=run_inputs),)
