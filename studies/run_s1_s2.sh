#!/usr/bin/env bash
# Resume S1, then S2, from the frozen code they were started with (commit 3e45456), as
# pre-registered. Run from the main checkout:  bash studies/run_s1_s2.sh  (background it: hours).
# The frozen code predates probe sweep's worker-priority fix: if anything else runs on the
# machine, renice the trials (`renice -n 0 -p $(pgrep -f ray::_ray_trial)`), or they starve.
set -euo pipefail
main="$(cd "$(dirname "$0")/.." && pwd)"
frozen="${STUDY_CODE:-$main/../study_code}"
if [ ! -d "$frozen" ]; then
  git -C "$main" worktree add --detach "$frozen" 3e45456
  rm -rf "$frozen/studies" "$frozen/runs"
  ln -s "$main/studies" "$frozen/studies"
  ln -s "$main/runs" "$frozen/runs"
fi
mkdir -p "$main/runs/studies"
cd "$frozen"
export PYTHONPATH="$frozen" MUJOCO_GL=egl
"$main/.venv/bin/python" -m probe.cli sweep studies/s1-hgcbc-carl.toml --workers 2 >> runs/studies/s1.log 2>&1
"$main/.venv/bin/python" -m probe.cli sweep studies/s2-hiql100-carl.toml --workers 2 >> runs/studies/s2.log 2>&1
