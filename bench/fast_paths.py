"""Where a HIQL step's time goes on this CPU, the GEMM limit, and what each faster route costs in accuracy.

    OMP_NUM_THREADS=1 .venv/bin/python bench/fast_paths.py gemm [--jax-python /tmp/jaxvenv/bin/python]
    OMP_NUM_THREADS=1 .venv/bin/python bench/fast_paths.py autotune [--batch-sizes 256,1024]
    OMP_NUM_THREADS=1 .venv/bin/python bench/fast_paths.py profile [--agents hiql,hiql+carl] [--batch-sizes 256,1024]
    OMP_NUM_THREADS=1 .venv/bin/python bench/fast_paths.py options [--agent hiql] [--batch-size 256] [--steps 100]

``gemm``: GFLOP/s of one linear layer's three GEMMs (forward x·Wᵀ, input gradient g·W, weight
gradient gᵀ·x) at 512×512 and of a large square sgemm, for every route torch 2.13 offers on a
CPU: MKL (torch's fp32 default), oneDNN fp32 (``torch.ops.mkldnn._linear_pointwise``, and
``torch.backends.mkldnn.matmul.fp32_precision`` set to "bf16"/"tf32", which sends fp32 matmuls to
oneDNN with that fpmath mode), bf16 tensors; and, with ``--jax-python``, the same GEMMs in
JAX/XLA in that interpreter (a separate venv; the fp32 peak reference).

``autotune``: one value MLP's forward and backward, eager against torch.compile (default and
max-autotune with inductor's C++ GEMM template).

``profile``: one agent's full training step (the training loop's own samplers and
:class:`probe.training.steps.PlainStep`) under torch.profiler; self CPU time per step by
class (GEMM forward / backward, elementwise and other aten ops, the optimiser, sampling, and
the rest: Python, dispatcher, autograd engine), the step's GEMM FLOPs
(``torch.utils.flop_counter``) and their time at the measured GEMM rates.

``options``: steps/s of the step under each route, from one initialisation and one batch
stream, and the max |difference| of the loss trajectory, of the final weights and the linear
CKA of φ on fixed (s, g) pairs against the fp32 default; a second seed of the default gives the
seed-to-seed scale.

Nothing here changes probe's defaults: every route is switched on inside this process only.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import subprocess
import sys
import time
from collections import defaultdict
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

GEMM_OPS = {"aten::mm", "aten::addmm", "aten::bmm", "aten::baddbmm", "mkldnn::_linear_pointwise"}
BACKWARD = "autograd::engine::evaluate_function"

JAX_GEMM = r"""
import json, sys, time
import jax, jax.numpy as jnp
rows = []
for m, k, n, kind in json.loads(sys.argv[1]):
    key = jax.random.PRNGKey(0)
    a = jax.random.normal(key, (k, m) if kind == "tn" else (m, k), jnp.float32)
    b = jax.random.normal(key, (n, k) if kind == "nt" else (k, n), jnp.float32)
    f = {"nt": jax.jit(lambda a, b: a @ b.T), "nn": jax.jit(lambda a, b: a @ b),
         "tn": jax.jit(lambda a, b: a.T @ b)}[kind]
    f(a, b).block_until_ready()
    reps = max(3, int(2e10 / (2 * m * k * n)))
    t0 = time.perf_counter()
    for _ in range(reps):
        out = f(a, b)
    out.block_until_ready()
    rows.append(2 * m * k * n * reps / (time.perf_counter() - t0) / 1e9)
print(json.dumps(rows))
"""


def timed(fn, flops: float, min_s: float = 0.5) -> float:
    """GFLOP/s of ``fn`` (warm once, then repeated for at least ``min_s``; best of three such runs)."""
    fn()
    best = float("inf")
    for _ in range(3):
        reps, t0 = 0, time.perf_counter()
        while (elapsed := time.perf_counter() - t0) < min_s / 3 or reps < 2:
            fn()
            reps += 1
        best = min(best, elapsed / reps)
    return flops / best / 1e9


@contextlib.contextmanager
def mkldnn_precision(value: str):
    """torch.backends.mkldnn.matmul.fp32_precision = ``value`` inside the block."""
    old = torch.backends.mkldnn.matmul.fp32_precision
    torch.backends.mkldnn.matmul.fp32_precision = value
    try:
        yield
    finally:
        torch.backends.mkldnn.matmul.fp32_precision = old


def onednn_linear(x, w, b=None):
    """fp32 x·wᵀ + b through oneDNN's matmul primitive (inductor's mkldnn linear op, no packing)."""
    return torch.ops.mkldnn._linear_pointwise(x, w, b, "none", [], "")


class OneDNNLinearFn(torch.autograd.Function):
    """F.linear with all three GEMMs (forward, input and weight gradient) in oneDNN fp32."""

    @staticmethod
    def forward(ctx, x, w, b):
        ctx.save_for_backward(x, w)
        ctx.has_bias = b is not None
        lead = x.shape[:-1]
        return onednn_linear(x.reshape(-1, x.shape[-1]), w, b).reshape(*lead, w.shape[0])

    @staticmethod
    def backward(ctx, g):
        x, w = ctx.saved_tensors
        g2, x2 = g.reshape(-1, g.shape[-1]), x.reshape(-1, x.shape[-1])
        gx = onednn_linear(g2, w.t()).reshape(x.shape) if ctx.needs_input_grad[0] else None  # oneDNN takes strides
        gw = onednn_linear(g2.t(), x2.t()) if ctx.needs_input_grad[1] else None
        gb = g2.sum(0) if ctx.has_bias and ctx.needs_input_grad[2] else None
        return gx, gw, gb


@contextlib.contextmanager
def onednn_linears():
    """Every nn.Linear's forward through :class:`OneDNNLinearFn` inside the block."""
    original = torch.nn.Linear.forward
    torch.nn.Linear.forward = lambda self, x: OneDNNLinearFn.apply(x, self.weight, self.bias)
    try:
        yield
    finally:
        torch.nn.Linear.forward = original


# --------------------------------------------------------------------------------------------- gemm


def gemm_table(jax_python: str | None) -> list[dict]:
    """GFLOP/s per route and shape (one thread unless OMP_NUM_THREADS says otherwise)."""
    shapes = [(256, 512, 512, "nt"), (256, 512, 512, "nn"), (512, 256, 512, "tn"),
              (1024, 512, 512, "nt"), (1024, 512, 512, "nn"), (512, 1024, 512, "tn"), (2048, 2048, 2048, "nn")]
    torch.manual_seed(0)
    rows = []
    jax_rates = None
    if jax_python:
        out = subprocess.run([jax_python, "-c", JAX_GEMM, json.dumps(shapes)], capture_output=True, text=True,
                             env=dict(os.environ, XLA_FLAGS="--xla_cpu_multi_thread_eigen=false "
                                      "intra_op_parallelism_threads=1") if torch.get_num_threads() == 1
                             else dict(os.environ))
        jax_rates = json.loads(out.stdout.split("\n")[-2]) if out.returncode == 0 else None
        if jax_rates is None:
            print(out.stderr[-2000:])
    for i, (m, k, n, kind) in enumerate(shapes):
        a = torch.randn((k, m) if kind == "tn" else (m, k))
        b = torch.randn((n, k) if kind == "nt" else (k, n))
        flops = 2 * m * k * n

        def op(a=a, b=b, kind=kind):
            return {"nt": lambda: a @ b.t(), "nn": lambda: a @ b, "tn": lambda: a.t() @ b}[kind]()

        ab, bb = a.bfloat16(), b.bfloat16()
        ref = op().double()
        row = {"shape": f"{m}x{k}x{n} {kind}", "mkl fp32": timed(op, flops)}
        lhs = a.t().contiguous() if kind == "tn" else a
        rhs = {"nt": b, "nn": b.t().contiguous(), "tn": b.t().contiguous()}[kind]
        row["onednn fp32 (_linear_pointwise)"] = timed(lambda lhs=lhs, rhs=rhs: onednn_linear(lhs, rhs), flops)
        row["onednn fp32, +transposes"] = timed(
            lambda a=a, b=b, kind=kind: onednn_linear(a.t().contiguous() if kind == "tn" else a,
                                                      b if kind == "nt" else b.t().contiguous()), flops)
        row["onednn max|diff| vs mkl / |ref|max"] = float((onednn_linear(lhs, rhs).double() - ref).abs().max()
                                                           / ref.abs().max())
        for precision in ("bf16", "tf32"):
            with mkldnn_precision(precision):
                row[f"fp32_precision={precision}"] = timed(op, flops)
                row[f"fp32_precision={precision} rel err"] = float((op().double() - ref).abs().max()
                                                                   / ref.abs().max())
        row["bf16 tensors"] = timed(lambda ab=ab, bb=bb, kind=kind: op(ab, bb, kind), flops)
        if jax_rates:
            row["jax/xla fp32"] = jax_rates[i]
        rows.append(row)
        print(json.dumps({k: (round(v, 8) if "err" in k or "diff" in k else round(v, 1))
                          if isinstance(v, float) else v for k, v in row.items()}), flush=True)
    return rows


def autotune_mlp(batch_size: int, steps: int = 20) -> list[dict]:
    """ms per forward+backward of OGBench's value MLP (Linear-GELU-LayerNorm × 3, 512 wide): eager (MKL),
    eager with oneDNN (fp32_precision="bf16"), torch.compile default and max-autotune with inductor's CPP GEMM
    template; the max |difference| of the input gradient against eager."""
    import torch._inductor.config as ic

    from models.encoders import MLP

    torch.manual_seed(0)
    net = MLP(14, (512, 512, 512), 1, True)
    x = torch.randn(batch_size, 14, requires_grad=True)

    def fwd_bwd(f):
        x.grad = None
        net.zero_grad(set_to_none=True)
        f(x).sum().backward()
        return x.grad.clone()

    ref = fwd_bwd(net)
    rows = []
    for name in ("eager (MKL)", "eager, fp32_precision=bf16 (oneDNN)", "compile (default)",
                 "compile max-autotune CPP,ATEN"):
        torch._dynamo.reset()
        ctx = mkldnn_precision("bf16") if "oneDNN" in name else (
            ic.patch(max_autotune=True, max_autotune_gemm_backends="CPP,ATEN") if "autotune" in name
            else contextlib.nullcontext())
        with ctx:
            f = torch.compile(net) if name.startswith("compile") else net
            t0 = time.perf_counter()
            grad = fwd_bwd(f)
            first = time.perf_counter() - t0
            t0 = time.perf_counter()
            for _ in range(steps):
                fwd_bwd(f)
            ms = (time.perf_counter() - t0) / steps * 1e3
        rows.append({"route": name, "batch": batch_size, "ms": ms, "first_call_s": first,
                     "max_grad_diff": float((grad - ref).abs().max())})
        print(json.dumps(rows[-1]), flush=True)
    return rows


# ------------------------------------------------------------------------------------------ profile


def build(agent: str, batch_size: int, seed: int = 0):
    """(model, optimiser, sample(step), cfg) of one agent on the default pointmaze dataset, as the loop builds them."""
    from probe.config import defaults
    from probe.data import datasets
    from probe.training.samplers import agent_samplers
    from probe.training.steps import make_optimizer
    from probe.training.trainables import build_agent_for

    ref = datasets.resolve_dataset("pointmaze")
    data = datasets.load_dataset(ref.train_path)
    cfg = dict(defaults.agent_config(agent, ref.name), batch_size=batch_size, seed=seed,
               obs_dim=int(data["observations"].shape[1]), action_dim=int(data["actions"].shape[1]))
    torch.manual_seed(seed)
    model = build_agent_for(cfg)
    opt = make_optimizer(model.parameters(), cfg)
    sample_batch, _ = agent_samplers(data, None, [cfg], [model], "cpu")
    rng = np.random.default_rng(seed)
    return model, opt, (lambda step: sample_batch(0, rng, step)), cfg, data


def make_stepper(model, opt, precision=None, compile: bool = False):
    """The loop's PlainStep for ``model``, started with ``opt``."""
    from probe.training.steps import PlainStep

    stepper = PlainStep(model, precision or contextlib.nullcontext(), model.update_target, compile)
    stepper.start([opt])
    return stepper


def classify(event, region: str | None) -> str:
    """The class of one profiler event's self time."""
    if region == "optimizer":
        return "optimizer"
    name = event.name
    backward = False
    parent = event.cpu_parent
    while parent is not None:
        if parent.name.startswith(BACKWARD):
            backward = True
            break
        parent = parent.cpu_parent
    if name in GEMM_OPS:
        return "GEMM backward" if backward else "GEMM forward"
    return "elementwise/other aten (backward)" if backward else "elementwise/other aten (forward)"


def region_of(event) -> str | None:
    """The record_function region (sample, loss, backward, optimizer, target) an event runs in."""
    node = event
    while node is not None:
        if node.name in ("sample", "loss", "backward", "optimizer", "target"):
            return node.name
        node = node.cpu_parent
    return None


def profiled_step(stepper, sample, step: int) -> None:
    """One step, as PlainStep.step, with the loop's sampling in front, in record_function regions."""
    from torch.profiler import record_function

    with record_function("sample"):
        batch = sample(step)
    with record_function("loss"), stepper.precision:
        loss, _ = stepper.loss(batch)
    stepper.opt.zero_grad(set_to_none=True)
    with record_function("backward"):
        loss.backward()
    with record_function("optimizer"):
        stepper.opt.step()
    with record_function("target"):
        stepper.after_step()


def gemm_flops(stepper, sample) -> float:
    """Matmul FLOPs of one step's loss, forward and backward."""
    from torch.utils.flop_counter import FlopCounterMode

    counter = FlopCounterMode(display=False)
    batch = sample(0)
    with counter:
        loss, _ = stepper.loss(batch)
        loss.backward()
    stepper.opt.zero_grad(set_to_none=True)
    return float(counter.get_total_flops())


def profile(agent: str, batch_size: int, steps: int, rates: dict) -> dict:
    """Shares of one agent's step (see the module docstring)."""
    from torch.profiler import ProfilerActivity
    from torch.profiler import profile as torch_profile

    model, opt, sample, _cfg, _ = build(agent, batch_size)
    stepper = make_stepper(model, opt)
    flops = gemm_flops(stepper, sample)
    for s in range(3):
        stepper.step([sample(s)])
    t0 = time.perf_counter()
    for s in range(steps):
        stepper.step([sample(s)])
    plain_ms = (time.perf_counter() - t0) / steps * 1e3
    with torch_profile(activities=[ProfilerActivity.CPU]) as prof:
        t0 = time.perf_counter()
        for s in range(steps):
            profiled_step(stepper, sample, s)
        prof_ms = (time.perf_counter() - t0) / steps * 1e3
    shares: dict[str, float] = defaultdict(float)
    counted = 0.0
    for event in prof.events():
        if event.name == "sample":  # numpy index draws and gathers: the region's whole time
            shares["sampling"] += event.cpu_time_total
            counted += event.cpu_time_total
            continue
        if event.name in ("loss", "backward", "optimizer", "target") or event.name.startswith(BACKWARD) \
                or event.name.startswith("autograd::engine") or event.name.startswith("Optimizer.") \
                or region_of(event) == "sample":
            continue
        us = event.self_cpu_time_total
        shares[classify(event, region_of(event))] += us
        counted += us
    per_step = {k: v / steps / 1e3 for k, v in shares.items()}
    per_step["Python, dispatcher, autograd engine (rest)"] = prof_ms - counted / steps / 1e3
    return {"agent": agent, "batch": batch_size, "ms_per_step": plain_ms, "profiled_ms_per_step": prof_ms,
            "gemm_gflop": flops / 1e9, "shares_ms": per_step,
            "gemm_ms_at": {k: flops / v / 1e6 for k, v in rates.items()}}


# ------------------------------------------------------------------------------------------ options


def linear_cka(a: np.ndarray, b: np.ndarray) -> float:
    """Linear CKA of two embeddings of the same points (1: the same up to rotation and scale)."""
    a, b = a - a.mean(0), b - b.mean(0)
    return float(np.linalg.norm(a.T @ b) ** 2 / (np.linalg.norm(a.T @ a) * np.linalg.norm(b.T @ b)))


@contextlib.contextmanager
def route(name: str):
    """The process-wide setting of one option (the default: nothing)."""
    if name == "onednn-fp32 linear":
        with onednn_linears():
            yield
    elif name.startswith("mkldnn fp32_precision="):
        with mkldnn_precision(name.split("=")[1]):
            yield
    elif name == "compile max-autotune (cpp gemm)":
        import torch._inductor.config as ic

        with ic.patch(max_autotune=True, max_autotune_gemm_backends="CPP,ATEN"):
            yield
    else:
        yield


class OptionRun:
    """One option's model, optimiser and step, trained chunk by chunk (so the options' chunks can alternate)."""

    def __init__(self, name: str, agent: str, batch_size: int, seed: int = 0):
        from probe.training.steps import autocast

        self.name, self.seed = name, seed
        self.model, opt, sample, cfg, self.data = build(agent, batch_size, seed)
        if name == "foreach Adam":
            opt = torch.optim.Adam(self.model.parameters(), lr=cfg["lr"], foreach=True)
        elif name == "for-loop Adam":
            opt = torch.optim.Adam(self.model.parameters(), lr=cfg["lr"], foreach=False)
        precision = autocast({"precision": "bf16"}) if name == "bf16 autocast" else None
        self.stepper = make_stepper(self.model, opt, precision, name.startswith("compile"))
        self.sample, self.step, self.losses, self.rates = sample, 0, [], []
        t0 = time.perf_counter()
        self.chunk(1, timed=False)  # compilation, first-touch allocations
        self.first_step_s = time.perf_counter() - t0

    def chunk(self, n: int, timed: bool = True) -> None:
        """``n`` more steps under this option's route; their rate when ``timed``."""
        batches = [self.sample(self.step + i) for i in range(n)]
        with route(self.name):
            t0 = time.perf_counter()
            for batch in batches:
                self.losses.append(self.stepper.step([batch])["loss"])
            dt = time.perf_counter() - t0
        self.step += n
        if timed:
            self.rates.append(n / dt)

    def result(self) -> dict:
        """Losses, final weights, φ on fixed pairs, the median chunk rate."""
        obs = torch.from_numpy(np.asarray(self.data["observations"], dtype=np.float32))
        pick = np.random.default_rng(123).integers(0, len(obs), size=(2, 2048))
        with torch.no_grad():
            phi = self.model.goal_rep(obs[pick[0]], obs[pick[1]]).numpy()
        weights = torch.cat([p.detach().flatten() for p in self.model.parameters()]).numpy()
        return {"name": self.name, "seed": self.seed, "steps_per_s": float(np.median(self.rates)),
                "first_step_s": self.first_step_s, "losses": [float(x) for x in self.losses], "weights": weights,
                "phi": phi}


def options(agent: str, batch_size: int, steps: int, names: list[str], chunk: int = 10) -> list[dict]:
    """Every option's row against the default (and the default's second seed); the options' chunks of
    ``chunk`` steps alternate (rotated order), and each rate is the median over its chunks."""
    runs = [OptionRun("default", agent, batch_size), OptionRun("default", agent, batch_size, seed=1)]
    runs += [OptionRun(n, agent, batch_size) for n in names]
    for c in range((steps - 1) // chunk):
        for k in range(len(runs)):
            runs[(c + k) % len(runs)].chunk(chunk)
    results = [r.result() for r in runs]
    base = results[0]
    rows = []
    for run in results:
        row = {"option": run["name"] + (f" (seed {run['seed']})" if run["seed"] else ""),
               "steps_per_s": round(run["steps_per_s"], 2), "first_step_s": round(run["first_step_s"], 2),
               "max_loss_diff": float(np.max(np.abs(np.array(run["losses"]) - np.array(base["losses"])))),
               "max_weight_diff": float(np.max(np.abs(run["weights"] - base["weights"]))),
               "final_loss": run["losses"][-1], "phi_cka_vs_default": linear_cka(run["phi"], base["phi"]),
               "phi_max_diff": float(np.max(np.abs(run["phi"] - base["phi"])))}
        rows.append(row)
        print(json.dumps(row), flush=True)
    return rows


def main() -> None:
    """Parse the subcommand and print its rows as JSON lines (and a summary)."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("what", choices=["gemm", "autotune", "profile", "options"])
    p.add_argument("--jax-python", default=None, help="a python with jax (the peer venv) for the XLA GEMM rates")
    p.add_argument("--agents", default="hiql,hiql+carl")
    p.add_argument("--agent", default="hiql")
    p.add_argument("--batch-sizes", default="256,1024")
    p.add_argument("--batch-size", type=int, default=256)
    p.add_argument("--steps", type=int, default=100)
    p.add_argument("--options", default="for-loop Adam,foreach Adam,onednn-fp32 linear,mkldnn fp32_precision=bf16,"
                   "bf16 autocast,compile")
    p.add_argument("--rates", default=None, help="JSON {route: GFLOP/s} for the profile's GEMM-limit column")
    p.add_argument("--out", type=Path, default=None, help="also write the rows as JSON here")
    args = p.parse_args()
    torch.set_num_threads(int(os.environ.get("OMP_NUM_THREADS", "1")))
    print(f"torch {torch.__version__}, {torch.get_num_threads()} thread(s), ATen CPU capability "
          f"{torch.backends.cpu.get_cpu_capability()}, load {os.getloadavg()[0]:.2f}", flush=True)
    if args.what == "gemm":
        rows = gemm_table(args.jax_python)
    elif args.what == "autotune":
        rows = [r for bs in args.batch_sizes.split(",") for r in autotune_mlp(int(bs))]
    elif args.what == "profile":
        rates = json.loads(args.rates) if args.rates else {}
        rows = []
        for agent in args.agents.split(","):
            for bs in [int(b) for b in args.batch_sizes.split(",")]:
                rows.append(profile(agent, bs, min(args.steps, 20), rates))
                print(json.dumps(rows[-1]), flush=True)
    else:
        names = [n for n in args.options.split(",") if n]
        rows = options(args.agent, args.batch_size, args.steps, names)
    print(f"load {os.getloadavg()[0]:.2f}")
    if args.out:
        args.out.write_text(json.dumps(rows, indent=1, default=float))


if __name__ == "__main__":
    main()
