"""The typed run specs (probe.config.schema): every shipped preset builds through them, a bad key or value is one
line, saved configs upgrade in one place, and a spec reads as the config mapping it replaces."""

from __future__ import annotations

import json

import pytest

from probe.config import defaults as config
from probe.config import schema
from probe.core.errors import ProbeError

DATASETS = {"pointmaze": "pointmaze-medium-navigate-v0", "antmaze": "antmaze-medium-navigate-v0",
            "humanoidmaze": "humanoidmaze-medium-navigate-v0", "cube": "cube-single-play-v0",
            "scene": "scene-play-v0", "puzzle": "puzzle-3x3-play-v0"}
DATASETS.update({"visual-" + family: "visual-" + name for family, name in DATASETS.items()})


def shipped_presets():
    """(name, spec class, config) of every config probe ships: each family's method config, each agent on each
    family's dataset, at both presets, and the rooms agents."""
    for preset in config.PRESETS:
        for family in config.FAMILIES:
            yield f"method/{family}/{preset}", schema.MethodSpec, config.config_for(family, preset)
            for agent in config.AGENTS:
                yield f"{agent}/{family}/{preset}", schema.AgentSpec, config.agent_config(agent, DATASETS[family],
                                                                                          preset)
    for agent in config.AGENTS:
        if config.split_agent(agent)[0] == "hiql" or agent.startswith("hgcbc"):
            yield f"rooms/{agent}", schema.AgentSpec, config.rooms_config(agent)


@pytest.mark.parametrize("name,cls,cfg", list(shipped_presets()), ids=lambda x: x if isinstance(x, str) else "")
def test_every_shipped_preset_builds_through_the_schema(name, cls, cfg):
    spec = schema.from_json(cfg, name)
    assert type(spec) is cls
    assert list(spec) == list(cfg)  # the order config.json has always had
    assert spec.to_json() == json.loads(json.dumps(cfg))
    assert all(spec[k] == (tuple(v) if isinstance(v, list) else v) for k, v in cfg.items())


def test_an_unknown_or_mistyped_key_is_one_line_naming_it():
    cfg = config.config_for("pointmaze")
    with pytest.raises(ProbeError, match=r"^here: 'rep_dimm' is not a config key of a method run$"):
        schema.MethodSpec.from_json(dict(cfg, rep_dimm=100), "here")
    with pytest.raises(ProbeError, match=r"here: rep_dim = '100' must be a int"):
        schema.MethodSpec.from_json(dict(cfg, rep_dim="100"), "here")
    with pytest.raises(ProbeError, match=r"here: layer_norm = 1 must be a bool"):
        schema.MethodSpec.from_json(dict(cfg, layer_norm=1), "here")
    with pytest.raises(ProbeError, match=r"here: k must be an integer in \[1, 10000\]"):
        schema.MethodSpec.from_json(dict(cfg, k=0), "here")
    with pytest.raises(ProbeError, match="not a config key of a method run"):
        schema.MethodSpec.from_json(dict(cfg, tau_target=0.005))  # an agent's key in a method's config
    with pytest.raises(ProbeError, match="temperature must be a finite number"):
        schema.MethodSpec.from_json(dict(cfg, temperature=float("nan")))


def test_a_saved_config_gets_todays_names_and_the_values_older_runs_meant():
    old = {"method": "carl", "tau": 0.2, "k": 25, "stride": 1}
    spec = schema.from_json(old, saved=True)
    assert spec["temperature"] == 0.2 and "tau" not in spec
    assert spec["idm_reduction"] == "mean" and spec["precision"] == "fp32"
    agent = schema.from_json({"agent": "hiql", "k": 25}, saved=True)
    assert type(agent) is schema.AgentSpec and agent["random_streams"] == "shared"
    fresh = schema.from_json(old)  # not a saved config: nothing is filled in
    assert "idm_reduction" not in fresh and fresh.get("idm_reduction") is None


def test_identity_keys_come_from_the_fields():
    assert set(schema.MethodSpec.identity_keys()) >= {"method", "dataset_sha256", "seed", "k", "temperature",
                                                      "idm_reduction", "drop_xy"}
    assert "steps" not in schema.MethodSpec.identity_keys()  # more steps resume a run
    agent = set(schema.AgentSpec.identity_keys())
    assert {"agent", "lambda_aux", "random_streams", "discount", "actor_inputs"} <= agent
    assert "drop_xy" not in agent
    assert schema.MethodSpec.later_defaults() == {"idm_reduction": "mean", "precision": "fp32"}
    for name, meta in schema.AgentSpec.fields().items():
        assert meta["doc"], name  # every field says what it is


def test_a_spec_reads_as_the_mapping_it_replaces():
    cfg = dict(config.config_for("pointmaze"), seed=3)
    spec = schema.from_json(cfg)
    assert spec["k"] == 25 and spec.get("agent") is None and dict(spec, seed=4)["seed"] == 4
    moved = spec.replace(drop_xy=True, seed=5)
    assert list(moved)[-1] == "drop_xy" and moved["seed"] == 5 and spec["seed"] == 3  # a copy, key appended
    assert spec == cfg and moved != cfg
    with pytest.raises(ProbeError, match="must be a bool"):
        spec.replace(drop_xy="yes")
    with pytest.raises(TypeError):
        spec["k"] = 3  # read-only
