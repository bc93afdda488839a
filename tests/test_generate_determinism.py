"""The pointmaze dataset's bytes depend neither on --workers nor on the CPU's dispatch (real env, real files)."""

import json
import os
import subprocess
import sys
from fractions import Fraction

import numpy as np
import pytest

from probe.core import io as pio
from probe.core.errors import ProbeError
from probe.data import datasets
from probe.data.generate import episodes, exact, pointmaze, run_generator
from probe.data.generate.episodes import episode_plan, open_work, run_pool

NAME = "pointmaze-medium-navigate-v0"
SMALL = dict(seed=0, episodes=4, episode_steps=150)


def _shas(paths) -> tuple[str, str]:
    return pio.sha256_file(paths[0]), pio.sha256_file(paths[1])


def test_unit_direction_rounds_as_ieee_arithmetic_says():
    """dx*dx + dy*dy rounded after each operation (no fused multiply-add), then a correctly rounded sqrt."""
    rng = np.random.default_rng(0)
    for frm, to in rng.normal(0, 10, (2000, 2, 2)):
        dx, dy = Fraction(float(to[0]) - float(frm[0])), Fraction(float(to[1]) - float(frm[1]))
        sq = float(Fraction(float(dx * dx)) + Fraction(float(dy * dy)))
        n = float(np.sqrt(sq)) + 1e-6
        np.testing.assert_array_equal(pointmaze.unit_direction(frm, to), [float(dx) / n, float(dy) / n])


def test_norm2_is_the_correctly_rounded_sum_of_the_rounded_squares():
    rng = np.random.default_rng(1)
    for x, y in rng.normal(0, 3, (2000, 2)):
        sq = float(Fraction(float(Fraction(float(x)) ** 2)) + Fraction(float(Fraction(float(y)) ** 2)))
        assert exact.norm2(x, y) == float(np.sqrt(sq))


def test_workers_get_the_baseline_libm_after_the_users_tunables(monkeypatch):
    monkeypatch.delenv("GLIBC_TUNABLES", raising=False)
    assert episodes.worker_env()["GLIBC_TUNABLES"] == episodes.BASELINE_LIBM
    assert "GLIBC_TUNABLES" not in episodes.worker_env(baseline_libm=False)
    monkeypatch.setenv("GLIBC_TUNABLES", "glibc.cpu.hwcaps=AVX2")
    # glibc applies a tunable's last setting, so the mask comes last
    assert episodes.worker_env()["GLIBC_TUNABLES"] == f"glibc.cpu.hwcaps=AVX2:{episodes.BASELINE_LIBM}"


def test_a_script_without_a_main_guard_can_generate(tmp_path):
    """Workers are fresh interpreters: they never re-import the calling script (multiprocessing's spawn does)."""
    script = tmp_path / "make.py"
    script.write_text("import pathlib\nfrom probe.data.generate import run_generator\n"
                      f"run_generator({NAME!r}, pathlib.Path({str(tmp_path / 'out')!r}), workers=1, progress=False, "
                      "seed=0, episodes=2, episode_steps=40)\nprint('generated')\n")
    done = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.strip().splitlines()[-1] == "generated", "the script ran once, in this process only"
    assert datasets.read_members(tmp_path / "out" / f"{NAME}.npz")["actions"].shape == (80, 2)


def test_workers_do_not_change_the_bytes(tmp_path):
    one = run_generator(NAME, tmp_path / "w1", workers=1, progress=False, **SMALL)
    two = run_generator(NAME, tmp_path / "w2", workers=2, progress=False, **SMALL)
    assert _shas(one) == _shas(two)
    meta = json.loads(two[2].read_text())
    assert meta["workers"] == 2 and meta["generator_version"] == 2
    assert meta["sha256"] == {one[0].name: _shas(one)[0], one[1].name: _shas(one)[1]}
    # another seed gives other bytes, so the comparison has teeth
    other = run_generator(NAME, tmp_path / "s1", workers=1, progress=False, **dict(SMALL, seed=1))
    assert _shas(other)[0] != _shas(one)[0]
    # episode i is episode i of any run: the first 3 of 4 episodes are a 3-episode run's
    three = run_generator(NAME, tmp_path / "e3", workers=1, progress=False, **dict(SMALL, episodes=3))
    a, b = datasets.read_members(one[0]), datasets.read_members(three[0])
    for k in pointmaze.DATASET_KEYS:
        np.testing.assert_array_equal(a[k][: 3 * SMALL["episode_steps"]], b[k], err_msg=k)


def test_interrupted_run_resumes_to_the_same_bytes(tmp_path):
    whole = run_generator(NAME, tmp_path / "whole", workers=1, progress=False, **SMALL)
    out = tmp_path / "resumed"
    work = out / f"{NAME}.work"
    # a run that stopped after two episodes: the run's params and those episodes' files are on disk
    params = pointmaze.job_params(NAME, SMALL["seed"], SMALL["episodes"], SMALL["episode_steps"])
    open_work(work, params)
    job = dict(params, work=str(work))
    pointmaze._run_tasks(job, [("train", 0), ("val", 0)], lambda n: None)
    ran = []
    run_pool(job, episode_plan(4, 1), lambda job, tasks, on_steps: ran.extend(tasks), workers=1, progress=False,
             baseline_libm=False)
    assert sorted(ran) == [("train", 1), ("train", 2), ("train", 3)], "finished episodes are not run again"
    resumed = run_generator(NAME, out, workers=1, progress=False, **SMALL)
    assert _shas(resumed) == _shas(whole)
    assert not work.exists(), "the work dir goes once the dataset is written"


def test_a_leftover_run_with_other_parameters_is_refused(tmp_path):
    open_work(tmp_path / f"{NAME}.work", {"name": NAME, "seed": 9})
    with pytest.raises(ProbeError, match="different parameters"):
        run_generator(NAME, tmp_path, workers=1, progress=False, **SMALL)
    assert not (tmp_path / f"{NAME}.npz").exists()


PROBE = """
import hashlib, json, math, pathlib, sys
import numpy as np, threadpoolctl
from numpy._core._multiarray_umath import __cpu_features__
from probe.data.generate import run_generator
paths = run_generator({name!r}, pathlib.Path(sys.argv[1]), workers=1, progress=False, **{small!r})
np.random.seed(0)
legacy = np.random.normal(0, 0.5, 400_000)  # OGBench's noise source: the legacy gaussian calls libm's log
print(json.dumps(dict(
    shas=[hashlib.sha256(p.read_bytes()).hexdigest() for p in paths[:2]],
    openblas=[i["architecture"] for i in threadpoolctl.threadpool_info() if i["internal_api"] == "openblas"],
    x86_v3=bool(__cpu_features__.get("X86_V3")),
    libm_log=hashlib.sha256(np.array([math.log(x) for x in np.linspace(1e-3, 9, 200_000)]).tobytes()).hexdigest(),
    legacy_normal=hashlib.sha256(legacy.tobytes()).hexdigest())))
"""


def _probe(tmp_path, tag: str, env: dict, code: str | None = None) -> dict:
    code = code or PROBE.format(name=NAME, small=SMALL)
    full = {k: v for k, v in os.environ.items() if k not in ("OPENBLAS_CORETYPE", "NPY_DISABLE_CPU_FEATURES",
                                                             "GLIBC_TUNABLES")}
    done = subprocess.run([sys.executable, "-c", code, str(tmp_path / tag)], env=dict(full, **env),
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    return json.loads(done.stdout.strip().splitlines()[-1])


@pytest.mark.slow
def test_dispatch_settings_do_not_change_the_bytes(tmp_path):
    """Another OpenBLAS kernel, numpy without its AVX2/FMA (X86_V3) loops and glibc's libm without its
    FMA/AVX2 variants: the old generator's noise source changes, the dataset does not."""
    from numpy._core._multiarray_umath import __cpu_features__

    has_v3 = bool(__cpu_features__.get("X86_V3"))
    alt = {"OPENBLAS_CORETYPE": "Prescott", "GLIBC_TUNABLES": "glibc.cpu.hwcaps=-AVX2,-FMA,-AVX"}
    if has_v3:
        alt["NPY_DISABLE_CPU_FEATURES"] = "X86_V3"
    base, other = _probe(tmp_path, "base", {}), _probe(tmp_path, "alt", alt)
    assert other["shas"] == base["shas"]
    # the settings took effect
    assert other["openblas"] != base["openblas"]
    if has_v3:
        assert base["x86_v3"] and not other["x86_v3"]
        # libm's log picks its FMA variant on an AVX2 + FMA CPU: without it, log and the legacy gaussian change
        assert other["libm_log"] != base["libm_log"]
        assert other["legacy_normal"] != base["legacy_normal"]


HUMANOID = "humanoidmaze-medium-navigate-v0"
TINY_HUMANOID = dict(seed=3, episodes=1, episode_steps=150, planner=dict(samples=16, iterations=1, horizon=12))
HUMANOID_PROBE = """
import functools, hashlib, json, pathlib, sys
import threadpoolctl
from probe.data.generate import episodes, humanoid
out = pathlib.Path(sys.argv[1])
shas = lambda paths: [hashlib.sha256(p.read_bytes()).hexdigest() for p in paths[:2]]
pooled = shas(humanoid.generate({name!r}, out / "pool", workers=1, progress=False, **{small!r}))
humanoid.run_pool = functools.partial(episodes.run_pool, baseline_libm=False)  # this process, its own libm
here = shas(humanoid.generate({name!r}, out / "here", workers=1, progress=False, **{small!r}))
print(json.dumps(dict(pooled=pooled, here=here,
    openblas=[i["architecture"] for i in threadpoolctl.threadpool_info() if i["internal_api"] == "openblas"])))
"""


@pytest.mark.slow
def test_humanoid_bytes_do_not_depend_on_the_cpus_dispatch(tmp_path):
    """Generator version 2: the MPC expert's episodes come out the same under another OpenBLAS kernel,
    numpy without X86_V3 and libm without FMA/AVX2; the CPU's own libm variant (version 1) does not."""
    from numpy._core._multiarray_umath import __cpu_features__

    has_v3 = bool(__cpu_features__.get("X86_V3"))
    alt = {"OPENBLAS_CORETYPE": "Prescott", "GLIBC_TUNABLES": "glibc.cpu.hwcaps=-AVX2,-FMA,-AVX"}
    if has_v3:
        alt["NPY_DISABLE_CPU_FEATURES"] = "X86_V3"
    code = HUMANOID_PROBE.format(name=HUMANOID, small=TINY_HUMANOID)
    base, other = _probe(tmp_path, "base", {}, code), _probe(tmp_path, "alt", alt, code)
    assert other["openblas"] != base["openblas"]
    assert base["pooled"] == other["pooled"]
    # the workers compute what a libm-masked process computes in-process ...
    assert other["here"] == other["pooled"]
    if has_v3:  # ... and an FMA + AVX2 CPU's own libm variant gives other bytes: the mask is what makes them equal
        assert base["here"] != base["pooled"]
