"""The typed run specs: every key a run's config may hold, its type, meaning, source, range and role.

A run of an encoder method (``probe train-ablations``) is a :class:`MethodSpec`, a run of a
hierarchical agent (``probe train``, the rooms study) an :class:`AgentSpec`; both are
:class:`RunSpec`. A spec is built from a mapping (:meth:`RunSpec.from_json`), which is the one place
where a saved config's renamed keys are mapped (:data:`LEGACY_KEYS`) and where an identity key added
after runs existed gets the value an older run meant (each field's ``later``). A mistyped or unknown key,
or a value of the wrong kind or out of its range (:mod:`probe.config.limits`), is a ProbeError of one line
when the spec is built. The values themselves (the paper's, OGBench's, the CPU budget) live in
:mod:`probe.config.defaults`; each field below names where its value comes from.

A spec is a read-only mapping of its present keys, in the order they were given: ``cfg["k"]``,
``cfg.get("aux")`` and ``dict(cfg)`` read it as the config dicts of earlier versions did, and
``config.json`` and the checkpoint keep their bytes. :meth:`RunSpec.replace` gives a changed copy, and
:meth:`RunSpec.to_json` the plain JSON written to ``config.json`` (docs/config.md).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterator, Mapping
from typing import Any, ClassVar

from probe.config import limits
from probe.core.errors import ProbeError

ABSENT = None  # a field the config does not hold: not in the mapping, not in config.json
# Config keys renamed since runs were saved: old name -> today's. ``tau`` was the InfoNCE temperature;
# OGBench's tau is the target-update rate (``tau_target``), so the temperature got a name of its own.
LEGACY_KEYS = {"tau": "temperature"}
_TYPES = {"int": (int,), "float": (int, float), "bool": (bool,), "str": (str,), "widths": (list, tuple),
          "any": (object,)}


def spec_field(kind: str, doc: str, *, cite: str | None = None, identity: bool = False, quantity: str | None = None,
               later: Any = None):
    """A spec field: its value kind (int, float, bool, str, widths or any), a one-line ``doc``, where its value
    comes from (``cite``), whether a resumed run must agree on it (``identity``), its range in
    :data:`probe.config.limits.LIMITS` (``quantity``) and the value a saved config without it means (``later``)."""
    meta = {"kind": kind, "doc": doc, "cite": cite, "identity": identity, "quantity": quantity, "later": later}
    return dataclasses.field(default=ABSENT, metadata=meta)


def _goal(value_kind: str, who: str, what: str, ogbench: str):
    """A goal-sampling field of the agents (an identity key): ``who``'s goals, ``what``, OGBench's value."""
    return spec_field(value_kind, f"{who} goals: {what}", cite=f"OGBench HGCDataset: {ogbench}", identity=True)


def _check_value(name: str, value, meta: dict, where: str):
    """``value`` of field ``name`` in its canonical type (widths as a tuple); ProbeError when of the wrong kind
    or out of range."""
    value_kind = meta["kind"]
    if value is None or value_kind in ("any",):
        return value
    if isinstance(value, bool) and value_kind in ("int", "float") or not isinstance(value, _TYPES[value_kind]):
        want = "a list of widths" if value_kind in ("widths",) else f"a {value_kind}"
        raise ProbeError(f"{where}: {name} = {value!r} must be {want}")
    if value_kind in ("float",) and not math.isfinite(value):
        raise ProbeError(f"{where}: {name} must be a finite number, got {value!r}")
    if value_kind in ("widths",):
        return limits.widths(value, f"{where}: {name}")
    if meta["quantity"]:
        limits.in_range(meta["quantity"], value, f"{where}: {name}")
    return value


@dataclasses.dataclass(frozen=True, kw_only=True, eq=False)
class RunSpec(Mapping):
    """What every training run shares (paper App. B, Table "Hyperparameters"; OGBench's ``impls/``)."""

    lr: float = spec_field("float", "Adam learning rate", cite="paper App. B: 0.0003", identity=True, quantity="lr")
    batch_size: int = spec_field("int", "batch size; also the number of InfoNCE candidates per row",
                                 cite="paper App. B: 1024 (states); cpu preset: bench/RESULTS.md", identity=True,
                                 quantity="batch_size")
    steps: int = spec_field("int", "gradient steps of the run", cite="paper App. B: 1M; cpu preset: bench/RESULTS.md",
                            quantity="steps")
    psi_hidden: tuple = spec_field("widths", "ψ(a_k) MLP widths of the CARL variants", cite="paper App. B",
                                   identity=True)
    head_hidden: tuple = spec_field("widths", "ξ regression head widths of the IDM ablations",
                                    cite="not in the paper; mirrors ψ", identity=True)
    layer_norm: bool = spec_field("bool", "LayerNorm after each hidden activation",
                                  cite="OGBench impls/utils/networks.py", identity=True)
    interior: bool = spec_field("bool", "goal offset i ~ U{1..k}; false: i = k (surface goals)",
                                cite="paper App. A, Goal Sampling", identity=True)
    idm_reduction: str = spec_field("str", "IDM loss reduction: sum (squared L2 per sample) or mean (F.mse_loss)",
                                    cite="paper Q3 ablation (sum); bench/RESULTS.md, IDM reduction", identity=True,
                                    later="mean")
    phi_hidden: tuple = spec_field("widths", "φ(s, g) MLP widths", cite="paper App. B: (512, 512, 512)",
                                   identity=True)
    rep_dim: int = spec_field("int", "width of φ", cite="paper App. B: 100 (10 for plain HIQL/HGCBC, OGBench)",
                              identity=True, quantity="rep_dim")
    precision: str = spec_field("str", "fp32, or bf16 autocast of the forward pass (fp32 weights and Adam state)",
                                identity=True, later="fp32")
    eval_interval: int = spec_field("int", "steps between validation losses", quantity="interval")
    eval_batches: int = spec_field("int", "fixed, seeded validation batches per evaluation (0: none)")
    checkpoint_interval: int = spec_field("int", "steps between checkpoints", quantity="interval")
    k: int = spec_field("int", "segment horizon", cite="paper App. B: 25 locomotion, 100 humanoid, 10 manipulation",
                        identity=True, quantity="k")
    stride: int = spec_field("int", "action stride within a segment", cite="paper App. B: 4 for humanoidmaze",
                             identity=True, quantity="stride")
    temperature: float = spec_field("float", "InfoNCE temperature τ", cite="paper App. B: 0.1 locomotion, 0.05 others",
                                    identity=True, quantity="temperature")
    preset: str = spec_field("str", "the budget preset: cpu (measured CPU budget) or paper")
    dataset: str = spec_field("str", "the training file's dataset name", identity=True)
    dataset_path: str = spec_field("str", "the training file")
    dataset_source: str = spec_field("str", "where the file came from: ogbench, generated, sample, filtered, file")
    dataset_sha256: str = spec_field("str", "sha256 of the training file's bytes", identity=True)
    seed: int = spec_field("int", "seed of the weights and the batch sampler", identity=True, quantity="seed")
    method: str = spec_field("str", "the trained method or agent (the run directory's name without its arm suffix)",
                             identity=True)
    obs_dim: int = spec_field("int", "observation width, from the dataset (H·W·C for image frames)",
                              quantity="obs_dim")
    obs_shape: tuple = spec_field("widths", "[H, W, C] of the image frames, from the dataset (visual runs only)",
                                  identity=True)
    encoder: str = spec_field("str", "the image trunk of φ (visual runs only): an Impala variant of OGBench",
                              cite="OGBench impls/hyperparameters.sh: --agent.encoder=impala_small", identity=True)
    p_aug: float = spec_field("float", "probability of a batch's random-crop augmentation (visual runs only)",
                              cite="OGBench impls/hyperparameters.sh: p_aug 0.5 for manipulation, none for mazes",
                              identity=True, quantity="probability")
    action_dim: int = spec_field("int", "action width, from the dataset", quantity="action_dim")
    torch_threads: int = spec_field("int", "torch threads of the last session (config.json only: CPU results are "
                                           "bit-identical at one thread count)")
    step: int = spec_field("int", "the checkpoint's step (a loaded run only)")

    key_order: tuple = dataclasses.field(default=(), repr=False, compare=False)  # the present keys, as given
    family: ClassVar[str] = "run"

    # -- the mapping of present keys -------------------------------------------------------------------------
    def __getitem__(self, key: str):
        if key not in self.key_order:
            raise KeyError(key)
        return getattr(self, key)

    def __iter__(self) -> Iterator[str]:
        return iter(self.key_order)

    def __len__(self) -> int:
        return len(self.key_order)

    def __eq__(self, other) -> bool:
        return isinstance(other, Mapping) and dict(self) == dict(other)

    __hash__ = None

    # -- building ----------------------------------------------------------------------------------------------
    @classmethod
    def fields(cls) -> dict[str, dict]:
        """{key: metadata} of every config key of this kind of run (not ``key_order``)."""
        return {f.name: dict(f.metadata) for f in dataclasses.fields(cls) if f.metadata}

    @classmethod
    def identity_keys(cls) -> tuple[str, ...]:
        """The keys a resumed checkpoint must agree on (:func:`probe.training.runs.check_identity`)."""
        return tuple(name for name, meta in cls.fields().items() if meta["identity"])

    @classmethod
    def later_defaults(cls) -> dict[str, Any]:
        """{identity key added after runs existed: the value a saved config without it means}."""
        return {name: meta["later"] for name, meta in cls.fields().items() if meta["later"] is not None}

    @classmethod
    def from_json(cls, mapping: Mapping, where: str = "config", saved: bool = False) -> RunSpec:
        """The spec of ``mapping`` (a config dict, or a saved config with ``saved``: its :data:`LEGACY_KEYS`
        renamed, and a missing later identity key given the value an older run meant); ProbeError naming
        ``where`` for an unknown key or a value of the wrong kind or range."""
        items = dict(upgrade_keys(mapping))
        if saved:
            for key, value in cls.later_defaults().items():
                items.setdefault(key, value)
        known = cls.fields()
        values = {}
        for key, value in items.items():
            if key not in known:
                raise ProbeError(f"{where}: {key!r} is not a config key of a {cls.family} run")
            values[key] = _check_value(key, value, known[key], where)
        return cls(**values, key_order=tuple(values))

    def replace(self, **changes) -> RunSpec:
        """A copy with ``changes`` (a new key goes last), checked as :meth:`from_json` checks."""
        merged = dict(self)
        merged.update(changes)
        return type(self).from_json(merged, f"{self.get('method') or self.family} config")

    def to_json(self) -> dict:
        """The present keys as plain JSON values (tuples as lists), in their order: what config.json holds."""
        return {k: list(v) if isinstance(v, tuple) else v for k, v in self.items()}


@dataclasses.dataclass(frozen=True, kw_only=True, eq=False)
class MethodSpec(RunSpec):
    """A run of an encoder method: CARL or one of its three ablations (``probe train-ablations``)."""

    drop_xy: bool = spec_field("bool", "φ without the observation's global (x, y); trains into <method>-drop-xy/",
                               identity=True)
    family: ClassVar[str] = "method"


@dataclasses.dataclass(frozen=True, kw_only=True, eq=False)
class AgentSpec(RunSpec):
    """A run of a hierarchical agent: HIQL, HGCBC and their CARL or ablation variants (paper §4.3, App. A, B)."""

    agent: str = spec_field("str", "the agent: hiql, hgcbc, or <base>+<auxiliary objective>", identity=True)
    base: str = spec_field("str", "the hierarchical agent: hiql or hgcbc")
    aux: str = spec_field("str", "the auxiliary φ objective (carl or an ablation), None for the plain agent")
    lambda_aux: float = spec_field("float", "weight λ of the auxiliary objective: (1 − λ) L_agent + λ L_aux",
                                   cite="paper App. B, per objective and family group", identity=True)
    random_streams: str = spec_field("str", "separate: one generator per network and a stream for the auxiliary "
                                            "segments (common random numbers across agents)", identity=True,
                                     later="shared")
    actor_hidden: tuple = spec_field("widths", "actor MLP widths", cite="OGBench hiql.py actor_hidden_dims",
                                     identity=True)
    value_hidden: tuple = spec_field("widths", "value MLP widths (φ uses the same)",
                                     cite="OGBench hiql.py value_hidden_dims; paper: φ (512, 512, 512)", identity=True)
    tau_target: float = spec_field("float", "target network smoothing coefficient", cite="paper App. B; OGBench tau",
                                   identity=True)
    expectile: float = spec_field("float", "IQL expectile κ", cite="OGBench hiql.py: 0.7", identity=True)
    low_alpha: float = spec_field("float", "AWR temperature of the low-level actor", cite="paper App. B: 3.0",
                                  identity=True)
    high_alpha: float = spec_field("float", "AWR temperature of the high-level actor", cite="paper App. B: 3.0",
                                   identity=True)
    adv_clip: float = spec_field("float", "clip of exp(α·A)", cite="OGBench hiql.py: 100", identity=True)
    low_actor_rep_grad: bool = spec_field("bool", "low-level actor gradient into φ",
                                          cite="OGBench: False for states; HGCBC: True", identity=True)
    # OGBench's HGCDataset goal sampling: the share of value and actor goals at the current state, later in the
    # trajectory (geometric offsets or uniform) and drawn at random
    value_p_curgoal: float = _goal("float", "value", "share at the current state", "0.2")
    value_p_trajgoal: float = _goal("float", "value", "share later in the trajectory", "0.5")
    value_p_randomgoal: float = _goal("float", "value", "share drawn at random", "0.3")
    value_geom_sample: bool = _goal("bool", "value", "trajectory goals at a geometric offset", "True")
    actor_p_curgoal: float = _goal("float", "actor", "share at the current state", "0.0")
    actor_p_trajgoal: float = _goal("float", "actor", "share later in the trajectory", "1.0 (0.5 stitch, 0 explore)")
    actor_p_randomgoal: float = _goal("float", "actor", "share drawn at random", "0.0 (0.5 stitch, 1 explore)")
    actor_geom_sample: bool = _goal("bool", "actor", "trajectory goals at a geometric offset", "False")
    gc_negative: bool = spec_field("bool", "reward 0 at the goal and -1 elsewhere", cite="OGBench: True",
                                   identity=True)
    subgoal_steps: int = spec_field("int", "steps to the high-level actor's subgoal",
                                    cite="paper App. B: subgoal steps = k", identity=True, quantity="k")
    discount: float = spec_field("float", "discount γ", cite="paper App. B: 0.995 giant mazes and humanoid, else 0.99",
                                 identity=True)
    env_name: str = spec_field("str", "the OGBench env of the evaluation episodes")
    aux_dataset_sha256: str = spec_field("str", "sha256 of the file the auxiliary segments come from (rooms)",
                                         identity=True)
    actor_inputs: str = spec_field("str", "what the actors see: state (the paper's), or phi (rooms variant)",
                                   identity=True)
    family: ClassVar[str] = "agent"


def upgrade_keys(mapping: Mapping) -> dict:
    """``mapping`` with its :data:`LEGACY_KEYS` renamed (order kept; a dict without one is returned as it is);
    today's name wins if both exist."""
    if isinstance(mapping, dict) and not any(old in mapping for old in LEGACY_KEYS):
        return mapping
    out = {}
    for key, value in mapping.items():
        new = LEGACY_KEYS.get(key)
        if new is None:
            out[key] = value
        elif new not in mapping:
            out[new] = value
    return out


def spec_class(mapping: Mapping) -> type[RunSpec]:
    """The spec class of a config mapping: :class:`AgentSpec` when it names an agent, else :class:`MethodSpec`
    (the one place a config's kind is read from its keys)."""
    if isinstance(mapping, RunSpec):
        return type(mapping)
    return AgentSpec if mapping.get("agent") else MethodSpec


def run_name(mapping: Mapping) -> str | None:
    """The method or agent a config trains (a saved agent's config before ``method`` was written names only its
    agent)."""
    return mapping.get("method") or mapping.get("agent")


def is_agent(mapping: Mapping) -> bool:
    """Whether a config is a hierarchical agent's (:func:`spec_class`)."""
    return spec_class(mapping) is AgentSpec


def from_json(mapping: Mapping, where: str = "config", saved: bool = False) -> RunSpec:
    """The :class:`MethodSpec` or :class:`AgentSpec` of a config mapping (:func:`spec_class`,
    :meth:`RunSpec.from_json`)."""
    return spec_class(mapping).from_json(mapping, where, saved)
