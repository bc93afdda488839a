"""Training loop for the four objectives: checkpoints, resume, metrics (DESIGN §2, §5).

A run lives in ``<out>/<dataset>/<method>/seed<S>/`` with ``config.json``,
``checkpoint.pt`` and ``metrics.jsonl``, all written atomically. Rerunning with more
steps resumes from the checkpoint (model, optimiser, step, sampler RNG state); the same
seed gives bit-identical checkpoints on CPU.
"""

from __future__ import annotations

import contextlib
import io
import json
import time
from pathlib import Path

import numpy as np
import torch

from models import Method, build_method
from probe.errors import ProbeError
from probe.segments import SegmentBatcher, SegmentIndex
from probe import io as pio

# Format 2 keeps only tensors and plain containers in the pickle (model, optimiser) and
# everything else (sampler RNG, step, config) as one JSON string, so that every checkpoint
# loads with ``torch.load(weights_only=True)``: a checkpoint can never run code.
CHECKPOINT_FORMAT = 2
READABLE_FORMATS = (1, 2)  # format 1 (earlier versions) is read when the safe loader accepts it
# Config entries that define a run: a checkpoint trained with other values is not resumed.
IDENTITY_KEYS = ("method", "dataset", "dataset_sha256", "seed", "k", "stride", "tau", "lr", "batch_size",
                 "phi_hidden", "psi_hidden", "head_hidden", "rep_dim", "layer_norm", "interior", "precision")
# Identity keys added after runs already existed: a saved config without one was trained with this value.
LATER_IDENTITY_DEFAULTS = {"precision": "fp32"}
PRECISIONS = ("fp32", "bf16")
TRAIN_LOG_INTERVAL = 50  # steps between train-loss records in metrics.jsonl


def run_dir(out: Path, dataset_name: str, method: str, seed: int) -> Path:
    """``<out>/<dataset>/<method>/seed<S>``."""
    return Path(out) / dataset_name / method / f"seed{seed}"


def _jsonable(cfg: dict) -> dict:
    return json.loads(json.dumps(cfg, default=pio.json_default))


def load_checkpoint(path: Path) -> dict:
    """Load and check a checkpoint with the safe (weights-only) unpickler.

    Returns ``{"model", "optimizer", "rng", "step", "config"}``. A corrupt file, a file the
    safe loader refuses (a crafted pickle, or an old checkpoint holding other objects) and a
    checkpoint whose fields are malformed raise ProbeError; the file stays untouched and is
    never unpickled unsafely.
    """
    import pickle

    path = Path(path)
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as exc:
        first = str(exc).splitlines()[0][:160] if str(exc) else type(exc).__name__
        raise ProbeError(f"refused checkpoint {path}: the safe loader rejects it ({first}); probe never runs "
                         f"code from a checkpoint. If an older probe wrote it, remove {path.parent} and train it "
                         "again") from None
    except Exception as exc:  # torch raises many types for truncated/corrupt zips
        raise ProbeError(f"corrupt checkpoint {path}: {type(exc).__name__}: {str(exc).splitlines()[0][:120] if str(exc) else ''}") from None
    if not isinstance(ckpt, dict) or ckpt.get("format") not in READABLE_FORMATS or "model" not in ckpt:
        raise ProbeError(f"corrupt checkpoint {path}: not a probe checkpoint (format {CHECKPOINT_FORMAT})")
    if ckpt["format"] >= 2:
        try:
            meta = json.loads(ckpt.get("meta"))
        except (TypeError, ValueError):
            raise ProbeError(f"corrupt checkpoint {path}: its meta record is not JSON") from None
    else:
        meta = ckpt
    if not isinstance(meta, dict):
        raise ProbeError(f"corrupt checkpoint {path}: its meta record is not a mapping")
    out = {"model": ckpt["model"], "optimizer": ckpt.get("optimizer"), "rng": meta.get("rng"),
           "step": meta.get("step"), "config": meta.get("config")}
    if not isinstance(out["model"], dict):
        raise ProbeError(f"corrupt checkpoint {path}: its model weights are not a state dict")
    if not isinstance(out["config"], dict) or not (out["config"].get("method") or out["config"].get("agent")):
        raise ProbeError(f"corrupt checkpoint {path}: missing or malformed config")
    if isinstance(out["step"], bool) or not isinstance(out["step"], int) or out["step"] < 0:
        raise ProbeError(f"corrupt checkpoint {path}: step {out['step']!r} is not a non-negative integer")
    return out


def save_checkpoint(path: Path, model_state: dict, optimizer_state: dict, rng_state: dict, step: int,
                    cfg: dict) -> None:
    """torch.save (tensors and plain containers only; the rest as JSON) into memory, then an atomic write."""
    meta = json.dumps({"rng": rng_state, "step": int(step), "config": _jsonable(cfg)})
    buf = io.BytesIO()
    torch.save({"format": CHECKPOINT_FORMAT, "model": model_state, "optimizer": optimizer_state, "meta": meta}, buf)
    pio.write_bytes_atomic(path, buf.getvalue())


def _read_run(directory: Path) -> tuple[Path, dict]:
    """A run directory's checkpoint path and its loaded checkpoint."""
    ckpt_path = Path(directory) / "checkpoint.pt"
    if not ckpt_path.exists():
        raise ProbeError(f"no checkpoint in {directory}")
    return ckpt_path, load_checkpoint(ckpt_path)


def _restored(model, ckpt: dict, ckpt_path: Path):
    """``model`` with the checkpoint's weights, in eval mode, and the run's config with ``step``."""
    try:
        model.load_state_dict(ckpt["model"])
    except RuntimeError as exc:
        raise ProbeError(f"checkpoint {ckpt_path} does not match its config: {str(exc).splitlines()[0]}") from None
    model.eval()
    return model, dict(ckpt["config"], step=ckpt["step"])


def load_method(directory: Path) -> tuple[Method, dict]:
    """The trained method and its config from a run directory (for embedding)."""
    ckpt_path, ckpt = _read_run(directory)
    cfg = ckpt["config"]
    if cfg.get("agent"):  # a hierarchical agent (probe train): its φ
        return load_encoder(directory)
    return _restored(build_method(cfg["method"], cfg["obs_dim"], cfg["action_dim"], cfg), ckpt, ckpt_path)


def make_optimizer(params, cfg: dict) -> torch.optim.Adam:
    """Adam at ``cfg['lr']`` with the fused kernel: the same update rule as the default
    implementation, in one pass over all parameters (bench/RESULTS.md, issue 6)."""
    return torch.optim.Adam(params, lr=cfg["lr"], fused=True)


def autocast(cfg: dict, device: str = "cpu"):
    """The forward-pass precision context of ``cfg['precision']``: bf16 autocast or none."""
    precision = cfg.get("precision", "fp32")
    if precision not in PRECISIONS:
        raise ProbeError(f"unknown precision {precision!r}; choose one of {', '.join(PRECISIONS)}")
    if precision == "fp32":
        return contextlib.nullcontext()
    return torch.autocast(torch.device(device).type, dtype=torch.bfloat16)


def _check_identity(cfg: dict, saved: dict, where: Path, keys: tuple[str, ...] = IDENTITY_KEYS) -> None:
    def was(k):
        return saved.get(k, LATER_IDENTITY_DEFAULTS.get(k))

    diffs = [f"{k}: {was(k)!r} in the run, {cfg.get(k)!r} now" for k in keys
             if _jsonable({k: was(k)}) != _jsonable({k: cfg.get(k)})]
    if diffs:
        raise ProbeError(f"checkpoint in {where} was trained with other settings ({'; '.join(diffs[:3])}); "
                         "use another --out or remove that run")


def _resume(directory: Path, cfg: dict, model, opt, rng, identity_keys, what: str) -> tuple[int, list[dict]]:
    """Restore model, optimiser and sampler RNG from ``directory``'s checkpoint, if any;
    write config.json; return (step, the metrics rows up to that step)."""
    ckpt_path = directory / "checkpoint.pt"
    step = 0
    if ckpt_path.exists():
        ckpt = load_checkpoint(ckpt_path)
        _check_identity(cfg, ckpt["config"], directory, identity_keys)
        try:
            model.load_state_dict(ckpt["model"])
            opt.load_state_dict(ckpt["optimizer"])
            rng.bit_generator.state = ckpt["rng"]
        except (RuntimeError, ValueError, KeyError, TypeError, AttributeError) as exc:
            raise ProbeError(f"checkpoint {ckpt_path} does not match {what}: {str(exc).splitlines()[0]}") from None
        step = int(ckpt["step"])
    metrics = _read_metrics(directory / "metrics.jsonl", step)
    pio.write_json_atomic(directory / "config.json", _jsonable(cfg))
    return step, metrics


def _save_run(directory: Path, model, opt, rng, step: int, cfg: dict, metrics: list[dict]) -> None:
    """Checkpoint (model, optimiser, sampler RNG, step, config) and metrics, both atomically."""
    save_checkpoint(directory / "checkpoint.pt", model.state_dict(), opt.state_dict(), rng.bit_generator.state,
                    step, cfg)
    _write_metrics(directory / "metrics.jsonl", metrics)


def _val_batches(val: SegmentBatcher | None, cfg: dict, single: bool) -> list[dict]:
    if val is None:
        return []
    rng = np.random.default_rng(10_000 + cfg["seed"])
    return [val.sample(rng, cfg["batch_size"], single=single, interior=cfg["interior"]) for _ in range(cfg["eval_batches"])]


@torch.no_grad()
def _val_loss(model: Method, batches: list[dict]) -> float | None:
    if not batches:
        return None
    model.eval()
    losses = [model.loss(b)[0].item() for b in batches]
    model.train()
    return float(np.mean(losses))


def _read_metrics(path: Path, upto_step: int) -> list[dict]:
    if not path.exists():
        return []
    rows = []
    for line in path.read_text().splitlines():
        try:
            row = json.loads(line)
        except json.JSONDecodeError:
            continue  # a line from a crashed write; the checkpoint decides what is kept
        if row.get("step", 0) <= upto_step:
            rows.append(row)
    return rows


def _write_metrics(path: Path, rows: list[dict]) -> None:
    pio.write_bytes_atomic(path, "".join(json.dumps(r) + "\n" for r in rows).encode())


def train_method(method: str, train_data: dict, val_data: dict | None, cfg: dict, directory: Path,
                 progress: bool = True, device: str = "cpu", position: int | None = None) -> dict:
    """Train (or resume) one method to ``cfg['steps']``; returns the final metrics row.

    ``cfg`` must hold the dataset identity (``dataset``, ``dataset_sha256``), ``seed``,
    ``method`` and every hyperparameter of :mod:`probe.config`.
    """
    from tqdm import tqdm

    directory = Path(directory)
    cfg = dict(cfg, method=method)
    index = SegmentIndex(train_data, cfg["k"], cfg["stride"])
    batcher = SegmentBatcher(train_data, index, device)
    val = None
    if val_data is not None:
        try:
            val = SegmentBatcher(val_data, SegmentIndex(val_data, cfg["k"], cfg["stride"]), device)
        except ProbeError as exc:
            print(f"warning: no validation loss ({exc})")
    cfg["obs_dim"] = int(train_data["observations"].shape[1])
    cfg["action_dim"] = int(train_data["actions"].shape[1])

    torch.manual_seed(cfg["seed"])
    model = build_method(method, cfg["obs_dim"], cfg["action_dim"], cfg).to(device)
    opt = make_optimizer(model.parameters(), cfg)
    rng = np.random.default_rng(cfg["seed"])
    precision = autocast(cfg, device)  # checks cfg['precision'] before the run directory is touched
    step, metrics = _resume(directory, cfg, model, opt, rng, IDENTITY_KEYS, method)

    val_batches = _val_batches(val, cfg, model.single)
    total = int(cfg["steps"])
    window: list[float] = []
    last = metrics[-1] if metrics else {"step": step}
    if step >= total:
        return last
    if step == 0:
        row = {"step": 0, "val_loss": _val_loss(model, val_batches), "wall_s": 0.0, "cpu_s": 0.0}
        metrics.append(row)

    def checkpoint():
        _save_run(directory, model, opt, rng, step, cfg, metrics)

    wall0 = metrics[-1].get("wall_s", 0.0) if metrics else 0.0
    cpu0 = metrics[-1].get("cpu_s", 0.0) if metrics else 0.0
    t0, c0 = time.perf_counter(), time.process_time()
    model.train()
    bar = tqdm(total=total, initial=step, desc=f"{method} seed{cfg['seed']}", unit="step", disable=not progress,
               dynamic_ncols=True, position=position, leave=position is None)
    try:
        while step < total:
            batch = batcher.sample(rng, cfg["batch_size"], single=model.single, interior=cfg["interior"])
            with precision:
                loss, info = model.loss(batch)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            step += 1
            window.append(info["loss"])
            bar.update(1)
            row = None
            if step % TRAIN_LOG_INTERVAL == 0 or step == total:
                row = {"step": step, "train_loss": float(np.mean(window)), **{f"train_{k}": v for k, v in info.items() if k != "loss"}}
                window = []
            if step % cfg["eval_interval"] == 0 or step == total:
                row = row or {"step": step}
                row["val_loss"] = _val_loss(model, val_batches)
            if row is not None:
                elapsed = time.perf_counter() - t0
                row["wall_s"] = round(wall0 + elapsed, 3)
                row["cpu_s"] = round(cpu0 + time.process_time() - c0, 3)  # all threads' CPU time
                row["steps_per_s"] = round((step - last["step"]) / max(elapsed, 1e-9), 2)
                metrics.append(row)
                bar.set_postfix(loss=f"{row.get('train_loss', float('nan')):.4f}",
                                val=f"{row['val_loss']:.4f}" if row.get("val_loss") is not None else "-")
            if step % cfg["checkpoint_interval"] == 0 or step == total:
                checkpoint()
    finally:
        bar.close()
    return metrics[-1]


def final_losses(directory: Path) -> dict:
    """Last train and val loss recorded in a run's metrics.jsonl."""
    rows = _read_metrics(Path(directory) / "metrics.jsonl", 1 << 62)
    train = next((r["train_loss"] for r in reversed(rows) if "train_loss" in r), None)
    val = next((r["val_loss"] for r in reversed(rows) if r.get("val_loss") is not None), None)
    step = rows[-1]["step"] if rows else 0
    wall = rows[-1].get("wall_s") if rows else None
    return {"step": step, "train_loss": train, "val_loss": val, "wall_s": wall}


def find_runs(out: Path, dataset_name: str) -> dict[str, list[Path]]:
    """Every run directory with a checkpoint under ``<out>/<dataset>/``, by method name."""
    root = Path(out) / dataset_name
    runs: dict[str, list[Path]] = {}
    if not root.is_dir():
        return runs
    for ckpt in sorted(root.glob("*/seed*/checkpoint.pt")):
        runs.setdefault(ckpt.parent.parent.name, []).append(ckpt.parent)
    return runs


def random_encoder(family_cfg: dict, obs_dim: int, action_dim: int, seed: int = 0) -> tuple[Method, dict]:
    """The paper's random baseline: φ at its initialisation (seeded), never trained."""
    cfg = dict(family_cfg, method="random", seed=seed, obs_dim=obs_dim, action_dim=action_dim, step=0)
    torch.manual_seed(seed)
    model = build_method("random", obs_dim, action_dim, cfg)
    model.eval()
    return model, cfg


# ---------------------------------------------------------------------------------------
# Hierarchical agents (probe train): the same run directory, checkpoint, resume and metrics
# conventions as train_method, with OGBench's goal sampling and a target-network update.
# ---------------------------------------------------------------------------------------
AGENT_IDENTITY_KEYS = ("agent", "dataset", "dataset_sha256", "seed", "k", "stride", "tau", "lr", "batch_size",
                       "actor_hidden", "value_hidden", "psi_hidden", "head_hidden", "rep_dim", "layer_norm",
                       "interior", "discount", "expectile", "tau_target", "low_alpha", "high_alpha", "adv_clip",
                       "subgoal_steps", "lambda_aux", "low_actor_rep_grad", "value_p_curgoal", "value_p_trajgoal",
                       "value_p_randomgoal", "value_geom_sample", "actor_p_curgoal", "actor_p_trajgoal",
                       "actor_p_randomgoal", "actor_geom_sample", "gc_negative", "aux_dataset_sha256")


def load_agent(directory: Path, device: str = "cpu"):
    """The trained hierarchical agent and its config (with ``step``) from a ``probe train`` run directory."""
    from models.agents import build_agent

    ckpt_path, ckpt = _read_run(directory)
    cfg = ckpt["config"]
    if not cfg.get("agent"):
        raise ProbeError(f"{directory} is a {cfg.get('method')} encoder run, not an agent (probe train) run")
    agent, cfg = _restored(build_agent(cfg["obs_dim"], cfg["action_dim"], cfg), ckpt, ckpt_path)
    return agent.to(device), cfg


def load_encoder(directory: Path):
    """φ of an agent run (a module with ``embed(s, g)``) and its config: what probe umap/neighbours embed with."""
    agent, cfg = load_agent(directory)
    return agent.encoder, cfg


def train_agent(agent_name: str, train_data: dict, val_data: dict | None, cfg: dict, directory: Path,
                progress: bool = True, device: str = "cpu", aux_data: dict | None = None) -> dict:
    """Train (or resume) a hierarchical agent to ``cfg['steps']``; returns the final metrics row.

    ``cfg`` is :func:`probe.config.agent_config` plus the dataset identity and ``seed``.
    ``aux_data``: a dataset the auxiliary objective draws its segments from instead of
    ``train_data`` (the five-rooms experiment); its identity belongs in ``cfg``.
    Resuming restores the agent (target heads included), the optimiser, the step and the
    goal sampler's RNG, so an interrupted run ends bit-identical to an uninterrupted one.
    """
    from tqdm import tqdm

    from models.agents import build_agent
    from probe.goal_sampling import AgentBatcher

    directory = Path(directory)
    cfg = dict(cfg, agent=agent_name, method=agent_name)
    cfg["obs_dim"] = int(train_data["observations"].shape[1])
    cfg["action_dim"] = int(train_data["actions"].shape[1])
    torch.manual_seed(cfg["seed"])
    agent = build_agent(cfg["obs_dim"], cfg["action_dim"], cfg).to(device)
    aux = agent.aux is not None
    batcher = AgentBatcher(train_data, cfg, device, with_segments=aux, aux_data=aux_data)
    val = None
    if val_data is not None:
        try:
            val = AgentBatcher(val_data, cfg, device, with_segments=aux)
        except ProbeError as exc:
            print(f"warning: no validation loss ({exc})")
    opt = make_optimizer(agent.parameters(), cfg)
    rng = np.random.default_rng(cfg["seed"])
    step, metrics = _resume(directory, cfg, agent, opt, rng, AGENT_IDENTITY_KEYS, agent_name)

    val_rng = np.random.default_rng(10_000 + cfg["seed"])
    val_batches = [val.sample(val_rng, cfg["batch_size"], aux=aux, single=agent.single)
                   for _ in range(cfg["eval_batches"])] if val is not None else []

    @torch.no_grad()
    def val_loss():
        return float(np.mean([agent.loss(b)[0].item() for b in val_batches])) if val_batches else None

    total = int(cfg["steps"])
    last = metrics[-1] if metrics else {"step": step}
    if step >= total:
        return last
    if step == 0:
        metrics.append({"step": 0, "val_loss": val_loss(), "wall_s": 0.0, "cpu_s": 0.0})

    def checkpoint():
        _save_run(directory, agent, opt, rng, step, cfg, metrics)

    wall0 = metrics[-1].get("wall_s", 0.0) if metrics else 0.0
    cpu0 = metrics[-1].get("cpu_s", 0.0) if metrics else 0.0
    t0, c0 = time.perf_counter(), time.process_time()
    window: list[dict] = []
    bar = tqdm(total=total, initial=step, desc=agent_name, unit="step", disable=not progress, dynamic_ncols=True)
    try:
        while step < total:
            batch = batcher.sample(rng, cfg["batch_size"], aux=aux, single=agent.single)
            loss, info = agent.loss(batch)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            agent.update_target()
            step += 1
            window.append(info)
            bar.update(1)
            row = None
            if step % TRAIN_LOG_INTERVAL == 0 or step == total:
                means = {k: float(np.mean([w[k] for w in window])) for k in window[-1]}
                row = {"step": step, "train_loss": means.pop("loss"), **{f"train_{k}": v for k, v in means.items()}}
                window = []
            if step % cfg["eval_interval"] == 0 or step == total:
                row = row or {"step": step}
                row["val_loss"] = val_loss()
            if row is not None:
                elapsed = time.perf_counter() - t0
                row["wall_s"] = round(wall0 + elapsed, 3)
                row["cpu_s"] = round(cpu0 + time.process_time() - c0, 3)
                row["steps_per_s"] = round((step - last["step"]) / max(elapsed, 1e-9), 2)
                metrics.append(row)
                bar.set_postfix(loss=f"{row.get('train_loss', float('nan')):.3f}",
                                val=f"{row['val_loss']:.3f}" if row.get("val_loss") is not None else "-")
            if step % cfg["checkpoint_interval"] == 0 or step == total:
                checkpoint()
    finally:
        bar.close()
    return metrics[-1]
