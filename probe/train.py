"""Training loops for the four objectives and the hierarchical agents (DESIGN §2, §5).

Runs are laid out and checkpointed by :mod:`probe.runs`. Rerunning with more steps
resumes from the checkpoint (model, optimiser, step, sampler RNG state); the same seed
gives bit-identical checkpoints on CPU.
"""

from __future__ import annotations

import contextlib
import time
from pathlib import Path

import numpy as np
import torch

from models import Method, build_method
from probe.errors import ProbeError
from probe import io as pio
from probe.runs import IDENTITY_KEYS, LATER_IDENTITY_DEFAULTS, jsonable_config, load_checkpoint, read_metrics, save_run
from probe.segments import SegmentBatcher, SegmentIndex

PRECISIONS = ("fp32", "bf16")
TRAIN_LOG_INTERVAL = 50  # steps between train-loss records in metrics.jsonl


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
             if jsonable_config({k: was(k)}) != jsonable_config({k: cfg.get(k)})]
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
    metrics = read_metrics(directory / "metrics.jsonl", step)
    pio.write_json_atomic(directory / "config.json", jsonable_config(cfg))
    return step, metrics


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
    model = build_method(method, cfg["obs_dim"], cfg["action_dim"], cfg, window_len=index.window_len).to(device)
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
        save_run(directory, model, opt, rng, step, cfg, metrics)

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
        save_run(directory, agent, opt, rng, step, cfg, metrics)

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
