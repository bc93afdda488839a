"""Training: resume equals an uninterrupted run; same seed, same checkpoint; metrics."""

import json

import numpy as np
import pytest
import torch
from support import ToyTrainable, tiny_method_config, toy_data

from probe.core.errors import ProbeError
from probe.core.runtime import Runtime
from probe.data import datasets
from probe.training.loop import train, window_means
from probe.training.runs import final_losses, load_checkpoint, load_method, save_checkpoint

QUIET = Runtime(progress=False)  # the runs of these tests draw no progress bars


def _cfg(dataset_path, steps: int) -> dict:
    return tiny_method_config(dataset_path, steps, seed=1)


def _state(directory):
    return load_checkpoint(directory / "checkpoint.pt")


def _assert_same(a, b):
    assert a["step"] == b["step"]
    for key in a["model"]:
        assert torch.equal(a["model"][key], b["model"][key]), key
    for pa, pb in zip(a["optimizer"]["state"].values(), b["optimizer"]["state"].values()):
        assert all(torch.equal(pa[k], pb[k]) for k in pa)
    assert a["rng"] == b["rng"]


def test_resume_matches_uninterrupted_and_same_seed_is_bit_identical(tmp_path, tiny_pointmaze):
    data = datasets.load_dataset(tiny_pointmaze)
    val = datasets.load_dataset(datasets.val_path_for(tiny_pointmaze))
    for method in ("carl", "single-action-idm"):
        full, again, parts = tmp_path / method / "full", tmp_path / method / "again", tmp_path / method / "parts"
        train([dict(_cfg(tiny_pointmaze, 30), method=method)], [full], data, val, QUIET)
        train([dict(_cfg(tiny_pointmaze, 30), method=method)], [again], data, val, QUIET)
        _assert_same(_state(full), _state(again))
        assert (full / "checkpoint.pt").read_bytes() == (again / "checkpoint.pt").read_bytes()
        train([dict(_cfg(tiny_pointmaze, 20), method=method)], [parts], data, val, QUIET)
        assert _state(parts)["step"] == 20
        train([dict(_cfg(tiny_pointmaze, 30), method=method)], [parts], data, val, QUIET)
        _assert_same(_state(full), _state(parts))
        rows = [json.loads(line) for line in (parts / "metrics.jsonl").read_text().splitlines()]
        steps = [r["step"] for r in rows]
        assert steps == sorted(steps) and len(steps) == len(set(steps)) and steps[-1] == 30
        assert all(r.get("val_loss") is not None for r in rows if r["step"] % 10 == 0)
        assert final_losses(parts)["val_loss"] is not None


def test_load_method_restores_the_trained_encoder(tmp_path, tiny_pointmaze):
    data = datasets.load_dataset(tiny_pointmaze)
    directory = tmp_path / "run"
    train([dict(_cfg(tiny_pointmaze, 10), method="multi-action-idm")], [directory], data, None, QUIET)
    model, cfg = load_method(directory)
    assert cfg["method"] == "multi-action-idm" and cfg["step"] == 10
    s = torch.as_tensor(data["observations"][:4])
    assert model.embed(s, s).shape == (4, 8)
    saved = json.loads((directory / "config.json").read_text())
    assert saved["k"] == 5 and saved["dataset_sha256"] == cfg["dataset_sha256"]


def test_bf16_training_learns_and_resumes_bit_identically(tmp_path, tiny_pointmaze):
    data = datasets.load_dataset(tiny_pointmaze)
    val = datasets.load_dataset(datasets.val_path_for(tiny_pointmaze))
    cfg = dict(_cfg(tiny_pointmaze, 30), precision="bf16")
    full, parts = tmp_path / "full", tmp_path / "parts"
    train([dict(cfg, method="carl")], [full], data, val, QUIET)
    train([dict(dict(cfg, steps=20), method="carl")], [parts], data, val, QUIET)
    train([dict(cfg, method="carl")], [parts], data, val, QUIET)
    _assert_same(_state(full), _state(parts))
    rows = [json.loads(line) for line in (full / "metrics.jsonl").read_text().splitlines()]
    val_losses = [r["val_loss"] for r in rows if r.get("val_loss") is not None]
    assert val_losses[-1] < val_losses[0]  # it trains, in bf16
    assert json.loads((full / "config.json").read_text())["precision"] == "bf16"


def test_run_saved_before_precision_existed_resumes_as_fp32_only(tmp_path, tiny_pointmaze):
    data = datasets.load_dataset(tiny_pointmaze)
    directory = tmp_path / "run"
    train([dict(_cfg(tiny_pointmaze, 10), method="single-action-idm")], [directory], data, None, QUIET)
    ckpt = _state(directory)
    del ckpt["config"]["precision"]  # as written before the precision option
    save_checkpoint(directory / "checkpoint.pt", ckpt["model"], ckpt["optimizer"], ckpt["rng"], ckpt["step"],
                    ckpt["config"])
    with pytest.raises(ProbeError, match="precision: 'fp32' in the run, 'bf16' now"):
        train([dict(_cfg(tiny_pointmaze, 20), precision="bf16", method="single-action-idm")], [directory], data, None,
              QUIET)
    rows = train([dict(_cfg(tiny_pointmaze, 20), method="single-action-idm")], [directory], data, None, QUIET)
    assert rows[0]["step"] == 20


def test_unknown_precision_is_a_clear_error(tmp_path, tiny_pointmaze):
    data = datasets.load_dataset(tiny_pointmaze)
    with pytest.raises(ProbeError, match="unknown precision 'fp16'"):
        train([dict(_cfg(tiny_pointmaze, 10), precision="fp16", method="carl")], [tmp_path / "r"], data, None, QUIET)


class _Line(torch.nn.Module):
    """y = w·x on batches drawn from the sampler RNG; info as the real losses return it."""

    def __init__(self):
        super().__init__()
        self.w = torch.nn.Parameter(torch.zeros(3))

    def loss(self, batch):
        err = (batch["x"] @ self.w - batch["y"]).square()
        loss = err.mean()
        return loss, {"loss": loss.detach(), "max_err": err.detach().max()}


def _line_batch(rng, step=None):
    x = torch.as_tensor(rng.standard_normal((8, 3)), dtype=torch.float32)
    return {"x": x, "y": x @ torch.tensor([1.0, -2.0, 0.5])}


def test_fit_calls_the_hook_every_step_logs_window_means_and_resumes(tmp_path):
    # a config that a checkpoint reader accepts (a known method, k, stride and sizes); the model is a toy
    cfg = dict(method="single-action-idm", k=1, stride=1, obs_dim=3, action_dim=1, seed=3, steps=60, lr=0.05,
               eval_interval=30, checkpoint_interval=30, eval_batches=2)
    calls, data = [], toy_data(3, 1)

    def toy(val=True, hook=True):
        return ToyTrainable(_Line(), _line_batch, _line_batch if val else None,
                            after=(lambda: calls.append(1)) if hook else None)

    full = train([cfg], [tmp_path / "full"], data, None, QUIET, trainable=toy())[0]
    assert len(calls) == 60 and full["step"] == 60 and full["val_loss"] < 0.1
    rows = [json.loads(line) for line in (tmp_path / "full" / "metrics.jsonl").read_text().splitlines()]
    assert [r["step"] for r in rows] == [0, 30, 50, 60] and isinstance(rows[2]["train_max_err"], float)
    assert train([dict(cfg, steps=20)], [tmp_path / "parts"], data, None, QUIET,
                 trainable=toy(val=False, hook=False))[0]["step"] == 20
    calls.clear()
    train([cfg], [tmp_path / "parts"], data, None, QUIET, trainable=toy())
    assert len(calls) == 40
    _assert_same(_state(tmp_path / "full"), _state(tmp_path / "parts"))
    with pytest.raises(ProbeError, match="seed: 3 in the run, 4 now"):
        train([dict(cfg, seed=4, steps=70)], [tmp_path / "full"], data, None, QUIET, trainable=toy(val=False))


def test_window_means_are_the_means_of_the_items():
    window = [{"loss": torch.tensor(v, dtype=torch.float32), "acc": torch.tensor(v / 3, dtype=torch.bfloat16)}
              for v in (0.1, 0.7, 2.3)]
    means = window_means(window)
    assert list(means) == ["loss", "acc"]
    assert means["loss"] == float(np.mean([w["loss"].item() for w in window]))
    assert means["acc"] == float(np.mean([w["acc"].item() for w in window]))
