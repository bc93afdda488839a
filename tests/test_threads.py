"""The thread rule of probe.cli.main: OpenMP's wait policy is PASSIVE in every probe process unless the user set it.

Checked in fresh processes, since OpenMP reads its environment once, when torch loads.
"""

from __future__ import annotations

import os
import subprocess
import sys

from probe.cli.main import THREAD_RULE, apply_thread_rule

# Runs probe's entry point on a command (its --help: nothing trained), then reports the
# environment torch's OpenMP saw and whether torch was loaded only after the rule was set.
PROBE = """
import os, sys
from probe import cli
assert "torch" not in sys.modules
cli.main(["train-ablations", "--help"])
import torch
print(os.environ.get("OMP_WAIT_POLICY"), "torch" in sys.modules, torch.get_num_threads())
"""


def _run(env_update: dict) -> list[str]:
    env = {k: v for k, v in os.environ.items() if k not in THREAD_RULE}
    env.update(env_update)
    out = subprocess.run([sys.executable, "-c", PROBE], env=env, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    return out.stdout.split()[-3:]


def test_a_probe_process_runs_with_the_passive_wait_policy():
    policy, loaded, threads = _run({})
    assert policy == "PASSIVE" and loaded == "True" and int(threads) >= 1


def test_a_wait_policy_the_user_set_is_kept():
    assert _run({"OMP_WAIT_POLICY": "ACTIVE"})[0] == "ACTIVE"


def test_apply_thread_rule_reports_what_it_set():
    env = {}
    assert apply_thread_rule(env) == {"OMP_WAIT_POLICY": "PASSIVE"} and env == {"OMP_WAIT_POLICY": "PASSIVE"}
    assert apply_thread_rule(env) == {}  # already set: kept, nothing new


def test_spawned_workers_inherit_the_rule(tmp_path):
    """train-ablations --jobs workers are spawned: they start with the parent's environment."""
    script = tmp_path / "spawn_check.py"
    script.write_text("import os, multiprocessing as mp\n"
                      "from probe.cli.main import apply_thread_rule\n"
                      "def policy():\n"
                      "    return os.environ.get('OMP_WAIT_POLICY')\n"
                      "if __name__ == '__main__':\n"
                      "    apply_thread_rule()\n"
                      "    with mp.get_context('spawn').Pool(1) as pool:\n"
                      "        print(pool.apply(policy))\n")
    env = {k: v for k, v in os.environ.items() if k not in THREAD_RULE}
    out = subprocess.run([sys.executable, str(script)], env=env, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split()[-1] == "PASSIVE"
