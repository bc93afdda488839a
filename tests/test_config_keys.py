"""The InfoNCE temperature's config key is ``temperature``; runs saved with its old name ``tau`` load and resume."""

import json

import pytest
import torch
from support import tiny_method_config

from probe.cli.main import main
from probe.config import defaults as config
from probe.core import io as pio
from probe.core.errors import ProbeError
from probe.core.runtime import Runtime
from probe.data import datasets
from probe.training.loop import train
from probe.training.runs import LEGACY_KEYS, load_agent, load_checkpoint, load_method, save_checkpoint, upgrade_config

QUIET = Runtime(progress=False)  # the runs of these tests draw no progress bars


def _method_cfg(dataset_path, steps: int) -> dict:
    return tiny_method_config(dataset_path, steps, seed=2)


def _as_saved_before_the_rename(directory):
    """Rewrite a run's checkpoint and config.json with the temperature under its old key ``tau``."""
    ckpt = load_checkpoint(directory / "checkpoint.pt")
    old = {("tau" if k == "temperature" else k): v for k, v in ckpt["config"].items()}
    assert "tau" in old and "temperature" not in old
    save_checkpoint(directory / "checkpoint.pt", ckpt["model"], ckpt["optimizer"], ckpt["rng"], ckpt["step"], old)
    saved = json.loads((directory / "config.json").read_text())
    saved["tau"] = saved.pop("temperature")
    pio.write_json_atomic(directory / "config.json", saved)


def test_the_defaults_name_the_temperature_and_not_tau():
    assert LEGACY_KEYS == {"tau": "temperature"}
    for cfg in (config.config_for("pointmaze"), config.agent_config("hiql+carl", "pointmaze-medium-navigate-v0"),
                config.rooms_config("hiql+carl")):
        assert "temperature" in cfg and "tau" not in cfg
    assert config.agent_config("hiql", "pointmaze-medium-navigate-v0")["tau_target"] == 0.005  # OGBench's tau


def test_upgrade_config_renames_in_place_and_keeps_todays_key():
    assert list(upgrade_config({"k": 5, "tau": 0.1, "lr": 1.0})) == ["k", "temperature", "lr"]
    assert upgrade_config({"k": 5, "tau": 0.1})["temperature"] == 0.1
    assert upgrade_config({"tau": 0.1, "temperature": 0.2}) == {"temperature": 0.2}
    plain = {"temperature": 0.1}
    assert upgrade_config(plain) is plain


def test_a_method_run_saved_with_tau_loads_embeds_and_resumes_the_same(tmp_path, tiny_pointmaze):
    data = datasets.load_dataset(tiny_pointmaze)
    val = datasets.load_dataset(datasets.val_path_for(tiny_pointmaze))
    full, old = tmp_path / "full", tmp_path / "old"
    train([dict(_method_cfg(tiny_pointmaze, 20), method="carl")], [full], data, val, QUIET)
    train([dict(_method_cfg(tiny_pointmaze, 10), method="carl")], [old], data, val, QUIET)
    _as_saved_before_the_rename(old)
    before = load_checkpoint(old / "checkpoint.pt")
    assert before["config"]["temperature"] == 0.1 and "tau" not in before["config"]
    model, cfg = load_method(old)
    assert cfg["temperature"] == 0.1 and model.temperature == 0.1
    again = train([dict(_method_cfg(tiny_pointmaze, 10), method="carl")], [tmp_path / "again"], data, val, QUIET)[0]
    fresh, _ = load_method(tmp_path / "again")
    s = torch.as_tensor(data["observations"][:16])
    g = torch.as_tensor(data["observations"][5:21])
    assert torch.equal(model.embed(s, g), fresh.embed(s, g)) and again["step"] == 10
    train([dict(_method_cfg(tiny_pointmaze, 20), method="carl")], [old], data, val, QUIET)  # resumes the old run
    a, b = load_checkpoint(full / "checkpoint.pt"), load_checkpoint(old / "checkpoint.pt")
    assert a["step"] == b["step"] == 20 and a["rng"] == b["rng"]
    assert all(torch.equal(a["model"][k], b["model"][k]) for k in a["model"])
    assert json.loads((old / "config.json").read_text())["temperature"] == 0.1
    with pytest.raises(ProbeError, match="temperature: 0.1 in the run, 0.2 now"):
        train([dict(dict(_method_cfg(tiny_pointmaze, 30), temperature=0.2), method="carl")], [old], data, val, QUIET)


def test_an_agent_run_saved_with_tau_loads_and_resumes(tmp_path, tiny_pointmaze):
    data = datasets.load_dataset(tiny_pointmaze)
    cfg = config.agent_config("hiql+carl", "pointmaze-medium-navigate-v0")
    cfg.update(steps=4, batch_size=16, k=5, subgoal_steps=5, rep_dim=8, value_hidden=(16, 16),
               actor_hidden=(16, 16), psi_hidden=(16,), seed=0, eval_interval=2, checkpoint_interval=2,
               dataset="tiny", dataset_sha256="x")
    full, old = tmp_path / "full", tmp_path / "old"
    train([dict(cfg, steps=6)], [full], data, None, QUIET)
    train([cfg], [old], data, None, QUIET)
    _as_saved_before_the_rename(old)
    agent, saved = load_agent(old)
    assert saved["temperature"] == agent.aux.temperature == cfg["temperature"]
    train([dict(cfg, steps=6)], [old], data, None, QUIET)
    a, b = load_checkpoint(full / "checkpoint.pt"), load_checkpoint(old / "checkpoint.pt")
    assert all(torch.equal(a["model"][k], b["model"][k]) for k in a["model"])


def test_tau_on_train_ablations_is_refused_in_one_line(capsys):
    for argv in (["--tau", "0.1"], ["--tau"], ["--tau=0.05"]):
        assert main(["train-ablations", *argv]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and "--tau is now --temperature" in err and "target-update" in err


def test_a_tau_override_names_its_new_key(tiny_pointmaze):
    from probe.training.run_config import build_run_config

    ref = datasets.resolve_dataset(None, str(tiny_pointmaze))
    with pytest.raises(ProbeError, match="override 'tau' is not a config key of carl \\(it is now 'temperature'\\)"):
        build_run_config("carl", ref, "pointmaze-medium-navigate-v0", seed=0, overrides={"tau": 0.2})
    cfg = build_run_config("carl", ref, "pointmaze-medium-navigate-v0", seed=0,
                           overrides={"temperature": 0.2})
    assert cfg["temperature"] == 0.2


@pytest.mark.parametrize("key, value, kind", [("rep_dim", "100", "an integer"), ("rep_dim", 100.0, "an integer"),
                                              ("layer_norm", 1, "true or false"), ("idm_reduction", 2, "a string"),
                                              ("phi_hidden", 512, "a list"), ("temperature", "0.1", "a number"),
                                              ("rep_dim", True, "an integer")])
def test_an_override_of_the_wrong_kind_is_refused_naming_its_key(tiny_pointmaze, key, value, kind):
    from probe.training.run_config import build_run_config

    ref = datasets.resolve_dataset(None, str(tiny_pointmaze))
    with pytest.raises(ProbeError, match=f"arm 'x': override {key} = .* must be {kind} \\(its default is "):
        build_run_config("carl", ref, "pointmaze-medium-navigate-v0", seed=0, overrides={key: value},
                         where="arm 'x'")


def test_an_override_of_the_right_kind_passes(tiny_pointmaze):
    from probe.training.run_config import build_run_config

    ref = datasets.resolve_dataset(None, str(tiny_pointmaze))
    cfg = build_run_config("carl", ref, "pointmaze-medium-navigate-v0", seed=0,
                           overrides={"temperature": 1, "layer_norm": False, "idm_reduction": "mean",
                                      "phi_hidden": (64, 64), "rep_dim": 12})
    assert (cfg["temperature"], cfg["layer_norm"], cfg["idm_reduction"], cfg["phi_hidden"], cfg["rep_dim"]) == \
        (1, False, "mean", (64, 64), 12)


def test_probe_sweep_refuses_a_wrong_kind_of_override_before_any_trial(tmp_path, tiny_pointmaze, capsys):
    out = tmp_path / "runs"
    spec = tmp_path / "s.toml"
    spec.write_text(f'name = "s"\nkind = "agent"\ndataset = "{tiny_pointmaze}"\nseeds = "0"\nsteps = 10\n'
                    f'out = "{out}"\nagents = ["hiql"]\n[overrides]\nlayer_norm = "yes"\n')
    assert main(["sweep", str(spec), "--workers", "1"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "override layer_norm = 'yes' must be true or false" in err
    assert not any(out.rglob("trial.json"))
