#!/usr/bin/env bash
# Resume S2 (S1 has finished), from the frozen code they were started with (commit 3e45456), as
# pre-registered. Run from the main checkout:  bash studies/s2-hiql100-carl/run.sh  (background it: hours).
# The frozen code predates probe sweep's worker-priority fix: if anything else runs on the
# machine, renice the trials (`renice -n 0 -p $(pgrep -f ray::_ray_trial)`), or they starve.
set -euo pipefail
main="$(cd "$(dirname "$0")/../.." && pwd)"
frozen="${STUDY_CODE:-$main/../study_code}"
if [ ! -d "$frozen" ]; then
  git -C "$main" worktree add --detach "$frozen" 3e45456
  rm -rf "$frozen/studies" "$frozen/runs"
  ln -s "$main/studies" "$frozen/studies"
  ln -s "$main/runs" "$frozen/runs"
fi
mkdir -p "$main/runs/studies"
# The current code checks first: a dataset regenerated on another CPU has another sha256, and the
# frozen sweep would then retrain and overwrite the committed trials; `--dry-run` refuses instead.
(cd "$main" && "$main/.venv/bin/python" -m probe sweep studies/s2-hiql100-carl/spec.toml --dry-run)
cd "$frozen"
export PYTHONPATH="$frozen" MUJOCO_GL=egl
# S1 finished on 2026-12-16 (16/16, committed). It is not rerun here: on another CPU the regenerated
# dataset differs bit-for-bit, every trial key changes, and the frozen code (which predates the
# sweep's refusal to overwrite committed results) would retrain S1 and overwrite its trials.
"$main/.venv/bin/python" -m probe sweep studies/s2-hiql100-carl/spec.toml --workers 2 >> runs/studies/s2.log 2>&1
