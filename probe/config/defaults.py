"""Hyperparameters, in one place (paper App. B, Table "Hyperparameters").

``config_for(family, preset)`` returns the training config of one env family. The
``paper`` preset is the paper's GPU schedule; ``cpu`` (the default) keeps every
hyperparameter but the number of steps and the batch size, which were chosen by
measurement on a 2-core machine (bench/RESULTS.md, "CPU default budget").
"""

from __future__ import annotations

from probe.core.errors import ProbeError

# OGBench's visual suite: the same envs rendered as 64×64×3 uint8 frames (``visual-<family>-...``).
VISUAL_PREFIX = "visual-"

# What the encoder methods (train-ablations) and the hierarchical agents (probe train) share.
SHARED = dict(
    lr=3e-4,  # Adam learning rate (paper: 0.0003)
    batch_size=1024,  # paper: 1024 for state-based tasks; also the number of InfoNCE candidates per row
    steps=1_000_000,  # paper: 1M gradient steps (states)
    psi_hidden=(256, 256),  # ψ(a_k) MLP dimensions (of the CARL variants)
    head_hidden=(256, 256),  # ξ regression head of the IDM ablations (paper leaves it open; mirrors ψ)
    layer_norm=True,  # OGBench's MLP: LayerNorm after each hidden activation
    interior=True,  # goal offset i ~ U{1..k} (paper App. A "Goal Sampling"); False: i = k ("surface")
    # Reduction of the IDM regression loss over the window × action entries of one sample:
    # "sum" (the default: the squared L2 norm ‖ξ(φ(s, g)) − a_k‖² per sample, averaged over the
    # batch, as the paper's Q3 ablation writes it) or "mean" (F.mse_loss; the default before
    # 2026-12-18, and what a saved config without the key means). Under (1 − λ)L_agent + λL_aux,
    # "mean" makes the IDM term window·action_dim times smaller (50× on pointmaze, 525× on
    # humanoidmaze); trained alone, the two differ by a constant factor that Adam's update
    # divides out up to its ε (bench/RESULTS.md, "IDM reduction").
    idm_reduction="sum",
)
# The paper's training budget per run (states), which every study verdict names its own against.
PAPER_BUDGET = dict(steps=SHARED["steps"], batch_size=SHARED["batch_size"])
COMMON = dict(
    SHARED,
    phi_hidden=(512, 512, 512),  # φ(s, g) MLP dimensions
    rep_dim=100,  # representation dimension
    precision="fp32",  # "fp32" or "bf16" (bf16 autocast of the forward pass, fp32 weights and Adam state)
    eval_interval=250,  # steps between validation losses
    eval_batches=4,  # validation batches (fixed, seeded) per evaluation
    checkpoint_interval=500,  # steps between checkpoints
)

# τ, the InfoNCE temperature, is the key ``temperature``: in OGBench ``tau`` is the target-update
# rate (``tau_target`` here), so a flag ported from there must not silently set the temperature.
FAMILIES = {
    # locomotion: k = 25, τ = 0.1, no stride
    "pointmaze": dict(k=25, stride=1, temperature=0.1),
    "antmaze": dict(k=25, stride=1, temperature=0.1),
    # humanoidmaze: k = 100 with action stride 4, τ = 0.1
    "humanoidmaze": dict(k=100, stride=4, temperature=0.1),
    # manipulation ("others" in the paper's table): k = 10, τ = 0.05
    "cube": dict(k=10, stride=1, temperature=0.05),
    "scene": dict(k=10, stride=1, temperature=0.05),
    "puzzle": dict(k=10, stride=1, temperature=0.05),
}
# A visual family takes its state twin's k, stride and τ (the paper's table has one row per family; its k sweep
# picks k = 10 for cube-single, the manipulation default) with OGBench's visual settings on top.
FAMILIES.update({VISUAL_PREFIX + name: dict(FAMILIES[name]) for name in
                 ("humanoidmaze", "antmaze", "cube", "scene", "puzzle")})
VISUAL = dict(
    encoder="impala_small",  # OGBench impls/hyperparameters.sh: every visual HIQL row has --agent.encoder=impala_small
    batch_size=256,  # OGBench impls/hyperparameters.sh: --agent.batch_size=256 on every visual row
    p_aug=0.0,  # OGBench: no augmentation on the visual mazes (p_aug unset)
)
# OGBench impls/hyperparameters.sh: --agent.p_aug=0.5 on visual cube, scene and puzzle.
VISUAL_P_AUG = {VISUAL_PREFIX + name: 0.5 for name in ("cube", "scene", "puzzle")}

# CPU default budget per family (steps, batch size); see bench/RESULTS.md for the measurement.
# pointmaze: measured (bench/budget_curves.py over 20k-step validation curves, 2026-12-12):
# every method has made 95 % of its measured improvement by 16,750 steps, and the four
# methods fit into 15 minutes on 2 cores (two at a time) up to ~20,600 steps at batch 256.
# antmaze shares pointmaze's networks and k, so its budget is taken over, not measured.
# humanoidmaze: 3,000 steps take 3 min 24 s for CARL on the idle machine (bench/RESULTS.md, "Neighbours on
# the shipped humanoid sample"); on the shipped 30k-step sample every method's validation minimum comes
# earlier (500-1,250 steps) and retrieval at 3,000 is unchanged from the minimum's (RESULTS, "Early stopping").
CPU_BUDGET = {
    "pointmaze": dict(steps=17000, batch_size=256),
    "antmaze": dict(steps=17000, batch_size=256),
    "humanoidmaze": dict(steps=3000, batch_size=256),
}
# Every other family, the visual ones included, takes humanoidmaze's budget (not measured for them; a visual
# method's step costs about 0.4 s of one core at batch 256, bench/RESULTS.md).
DEFAULT_CPU_BUDGET = dict(steps=3000, batch_size=256)
PRESETS = ("cpu", "paper")

VISUAL_FAMILIES = tuple(VISUAL_PREFIX + f for f in ("humanoidmaze", "antmaze", "cube", "scene", "puzzle"))


def dataset_family(name: str) -> str:
    """The env family of an OGBench dataset or env name: its first word (``pointmaze``, ``humanoidmaze``, ...), or
    ``visual-<first word>`` for a visual one (``visual-cube-single-play-v0`` -> ``visual-cube``)."""
    if name.startswith(VISUAL_PREFIX):
        return VISUAL_PREFIX + name[len(VISUAL_PREFIX):].split("-")[0]
    return name.split("-")[0]


def is_visual(family_or_name: str) -> bool:
    """Whether a family or dataset name is of OGBench's visual suite (image observations)."""
    return family_or_name.startswith(VISUAL_PREFIX)


def base_family(family: str) -> str:
    """The state family of a visual family (``visual-humanoidmaze`` -> ``humanoidmaze``); others as they are."""
    return family.removeprefix(VISUAL_PREFIX)


def _check_preset(preset: str) -> None:
    if preset not in PRESETS:
        raise ProbeError(f"unknown preset {preset!r} (known: {', '.join(PRESETS)})")


def config_for(family: str, preset: str = "cpu") -> dict:
    """Full config dict for an env family and preset (``cpu`` or ``paper``)."""
    if family not in FAMILIES:
        raise ProbeError(f"unknown env family {family!r} (known: {', '.join(FAMILIES)})")
    _check_preset(preset)
    cfg = dict(COMMON, **FAMILIES[family])
    if is_visual(family):
        cfg.update(visual_settings(family))
    if preset == "cpu":
        cfg.update(CPU_BUDGET.get(family, DEFAULT_CPU_BUDGET))
    cfg["preset"] = preset
    return cfg


def visual_settings(family: str) -> dict:
    """OGBench's visual settings of a visual family (:data:`VISUAL`, with its ``p_aug``)."""
    return dict(VISUAL, p_aug=VISUAL_P_AUG.get(family, VISUAL["p_aug"]))


# ---------------------------------------------------------------------------------------
# Hierarchical agents (HIQL, HGCBC and their CARL variants; paper §4.3, App. A and B).
# OGBench's HIQL (impls/agents/hiql.py, get_config) is the reference for every value not
# in the paper's table; the table's values override it where they differ (rep_dim 100 for
# the +CARL variants, subgoal steps = k).
# ---------------------------------------------------------------------------------------
AGENTS = ("hiql", "hiql+carl", "hgcbc", "hgcbc+carl",
          "hiql+single-action-carl", "hiql+multi-action-idm", "hiql+single-action-idm")
HIQL_COMMON = dict(
    SHARED,
    # "separate": every network initialised from its own (seed, name) generator and the
    # auxiliary segments drawn from their own stream, so that two agents with one seed share
    # weights and HIQL batches (common random numbers). Runs made before this
    # read as "shared" (one generator for everything) and are not resumed by this version.
    random_streams="separate",
    actor_hidden=(512, 512, 512),  # OGBench actor_hidden_dims (its actors have a constant unit std, const_std)
    value_hidden=(512, 512, 512),  # OGBench value_hidden_dims; φ uses the same (paper: φ (512, 512, 512))
    tau_target=0.005,  # target network smoothing coefficient (paper table; OGBench tau)
    expectile=0.7,  # IQL expectile κ
    low_alpha=3.0,  # AWR temperature of the low-level actor (paper: 3.0)
    high_alpha=3.0,  # AWR temperature of the high-level actor
    adv_clip=100.0,  # OGBench clips exp(α·A) at 100
    low_actor_rep_grad=False,  # OGBench: no low-actor gradient into φ for states (HGCBC sets True, see agent_config)
    # OGBench HGCDataset goal sampling (value goals; actor goals).
    value_p_curgoal=0.2,
    value_p_trajgoal=0.5,
    value_p_randomgoal=0.3,
    value_geom_sample=True,
    actor_p_curgoal=0.0,
    actor_p_trajgoal=1.0,
    actor_p_randomgoal=0.0,
    actor_geom_sample=False,
    gc_negative=True,  # reward 0 at the goal, -1 elsewhere
    eval_interval=1000,  # steps between validation losses
    eval_batches=2,
    checkpoint_interval=1000,
)
# rep_dim: 10 for plain HIQL/HGCBC (OGBench), 100 with CARL or an ablation (paper App. B).
PLAIN_REP_DIM, AUX_REP_DIM = 10, 100
# λ_aux per auxiliary objective and family group (paper table: CARL / Single-Action CARL / "Prediction").
LAMBDA_AUX = {
    "carl": {"humanoidmaze": 0.1, "locomotion": 0.3, "others": 0.7},
    "single-action-carl": {"humanoidmaze": 0.1, "locomotion": 0.5, "others": 0.1},
    "multi-action-idm": {"humanoidmaze": 0.1, "locomotion": 0.7, "others": 0.9},
    "single-action-idm": {"humanoidmaze": 0.1, "locomotion": 0.7, "others": 0.9},
}
# Families of the paper's "other locomotion" (everything else but humanoidmaze is "others").
LOCOMOTION = ("pointmaze", "antmaze")
# CPU default budget of the agents: a run of minutes. The studies chose their own budgets by pre-registered
# rules (5,000 steps for S1/S2, bench/RESULTS.md "HIQL vs HIQL+CARL"); this default was not measured.
AGENT_CPU_BUDGET = dict(steps=2000, batch_size=256)
# OGBench's per-dataset HIQL settings (impls/hyperparameters.sh), by dataset type (the word
# before the version): stitch datasets draw half the actor goals at random; explore datasets
# all of them, with AWR temperatures 10. OGBench's flat GCBC keeps its defaults on both, and
# so does HGCBC here (behaviour cloning towards a random goal imitates unrelated actions).
DATASET_TYPE_OVERRIDES = {
    "stitch": dict(actor_p_trajgoal=0.5, actor_p_randomgoal=0.5),
    "explore": dict(actor_p_trajgoal=0.0, actor_p_randomgoal=1.0, high_alpha=10.0, low_alpha=10.0),
}


def family_group(family: str) -> str:
    """``humanoidmaze``, ``locomotion`` (pointmaze, antmaze) or ``others`` (manipulation)."""
    return "humanoidmaze" if family == "humanoidmaze" else ("locomotion" if family in LOCOMOTION else "others")


def discount_for(dataset_name: str) -> float:
    """0.995 for {antmaze, pointmaze}-giant and humanoidmaze, else 0.99 (paper table, OGBench scripts)."""
    family = base_family(dataset_family(dataset_name))
    if family == "humanoidmaze" or (family in LOCOMOTION and "-giant-" in dataset_name):
        return 0.995
    return 0.99


def dataset_type(dataset_name: str) -> str:
    """``navigate``, ``stitch``, ``explore``, ``play``, ...: the word before the version (``-v0``)."""
    parts = dataset_name.split("-")
    return parts[-2] if len(parts) >= 3 else ""


def split_agent(agent: str) -> tuple[str, str | None]:
    """``hiql+carl`` -> (``hiql``, ``carl``); ``hgcbc`` -> (``hgcbc``, None)."""
    base, _, aux = agent.partition("+")
    return base, (aux or None)


def agent_config(agent: str, dataset_name: str, preset: str = "cpu") -> dict:
    """Full config of a hierarchical agent on a dataset (``preset``: ``cpu`` or ``paper``)."""
    if agent not in AGENTS:
        raise ProbeError(f"unknown agent {agent!r} (known: {', '.join(AGENTS)})")
    _check_preset(preset)
    family = dataset_family(dataset_name)
    if family not in FAMILIES:
        raise ProbeError(f"unknown env family {family!r} of dataset {dataset_name!r} (known: {', '.join(FAMILIES)})")
    fam = FAMILIES[family]
    base, aux = split_agent(agent)
    cfg = dict(HIQL_COMMON, k=fam["k"], stride=fam["stride"], temperature=fam["temperature"],
               subgoal_steps=fam["k"],
               discount=discount_for(dataset_name), agent=agent, base=base, aux=aux,
               rep_dim=AUX_REP_DIM if aux else PLAIN_REP_DIM,
               lambda_aux=LAMBDA_AUX[aux][family_group(base_family(family))] if aux else 0.0)
    if base == "hgcbc":
        cfg["low_actor_rep_grad"] = True  # no value function: φ learns from the low-level BC loss
    else:
        cfg.update(DATASET_TYPE_OVERRIDES.get(dataset_type(dataset_name), {}))
    if is_visual(family):
        cfg.update(visual_settings(family))
        cfg["low_actor_rep_grad"] = True  # OGBench impls/hyperparameters.sh: every visual HIQL row sets it
    cfg["phi_hidden"] = cfg["value_hidden"]  # φ is the value network's encoder; for probe umap/neighbours
    if preset == "cpu":
        cfg.update(AGENT_CPU_BUDGET)
    cfg["preset"] = preset
    return cfg


# Five-rooms experiment (paper §5.1; the paper gives no hyperparameters for it): short
# subgoals for 7 × 7 rooms, smaller networks so that `probe rooms` runs in minutes on a CPU.
ROOMS = dict(k=4, subgoal_steps=4, stride=1, temperature=0.1, discount=0.95, actor_hidden=(256, 256),
             value_hidden=(256, 256), psi_hidden=(128, 128), head_hidden=(128, 128),
             steps=3000, batch_size=256, eval_interval=1000, checkpoint_interval=1000,
             episodes_per_room=40, episode_steps=200)


def rooms_config(agent: str, preset: str = "cpu") -> dict:
    """Config of an agent for the rooms experiment: :func:`agent_config` with the ROOMS overrides."""
    cfg = agent_config(agent, "pointmaze-rooms-navigate-v0", preset)  # λ_aux, τ of "other locomotion"
    cfg.update({k: v for k, v in ROOMS.items() if k not in ("episodes_per_room", "episode_steps")})
    cfg["phi_hidden"] = cfg["value_hidden"]  # as agent_config: φ is the value network's encoder
    return cfg
