#!/usr/bin/env bash
# V1 (preregistration.md beside this file). Two stages, run from the main checkout:
#   bash studies/v1-visual-neighbours/run.sh prepare
#       freezes HEAD in a worktree beside the checkout (frozen-commit), makes or finds the visual dataset, checks that its
#       segments are the shipped state sample's (same qpos, valids, terminals: the pairing of the secondary), records its
#       sha256 (dataset-sha256), runs the frozen code's visual-training and study-rule tests, dry-runs both specs, and
#       trains nothing. Commit frozen-commit and dataset-sha256 before the first trial:
#         git add studies/v1-visual-neighbours/{frozen-commit,dataset-sha256} && git commit -m "V1: frozen code and dataset"
#   nohup bash studies/v1-visual-neighbours/run.sh > runs/studies/v1.log 2>&1 &
#       trains (or resumes) the 32 visual trials and the 8 state CARL trials (probe sweep; V1_WORKERS, default 1, at
#       niceness 10), and when all 40 have finished runs probe neighbours per seed on both, copies each neighbours.json to
#       neighbours/{visual,state}/seed<S>/ and writes v1.json and reading.txt (summarise.py, rule.py). Resumable: committed
#       trials are skipped, the others resume from their checkpoints; a finished search is not rerun.
#   Commit trials/, trials-state/ and neighbours/ as they finish.
set -euo pipefail
main="$(cd "$(dirname "$0")/../.." && pwd)"
cd "$main"
study=studies/v1-visual-neighbours
py="$main/.venv/bin/python"
record="$main/$study/frozen-commit"
sharec="$main/$study/dataset-sha256"
state_sha=773e832ea52bc832f83469a5cf6f664b2b05836f5c6b2931bf3bc53e335e77f5  # the shipped sample (N1's)
data="${PROBE_DATA:-$HOME/.cache/probe/data}"
visual="$data/visual-humanoidmaze-medium-navigate-v0.npz"
if [ -f "$record" ]; then commit="$(cat "$record")"; else commit="$(git rev-parse HEAD)"; fi
frozen="${STUDY_CODE:-$main/../study_code_${commit:0:7}}"
frozen_py() { (cd "$frozen" && PYTHONPATH="$frozen" PROBE_DATA="$data" MUJOCO_GL="${MUJOCO_GL:-egl}" OMP_NUM_THREADS=1 \
               nice -n 10 "$py" "$@"); }

if [ "${1:-}" = "prepare" ]; then
  [ -d "$frozen" ] || git worktree add --detach "$frozen" "$commit"
  [ "$(git -C "$frozen" rev-parse HEAD)" = "$commit" ] || { echo "V1: $frozen is not at $commit" >&2; exit 1; }
  for d in studies runs .venv; do
    [ -L "$frozen/$d" ] || { rm -rf "${frozen:?}/$d"; ln -s "$main/$d" "$frozen/$d"; }
  done
  frozen_py -m pytest -q -p no:cacheprovider tests/test_visual_training.py tests/test_study_rules.py -m "not slow"
  [ -f "$visual" ] || frozen_py -m probe data generate visual-humanoidmaze-medium-navigate-v0 --workers 1 --no-progress
  frozen_py - "$visual" "$main/probe/data/samples/humanoidmaze-medium-navigate-v0.npz" <<'EOF'
import sys
from pathlib import Path
import numpy as np
from probe.data import datasets
v, s = datasets.load_dataset(Path(sys.argv[1])), datasets.load_dataset(Path(sys.argv[2]))
assert v["observations"].dtype == np.uint8 and v["observations"].shape == (len(s["qpos"]), 64, 64, 3), "frames"
for key in ("qpos", "valids", "terminals"):
    assert np.array_equal(np.asarray(v[key]), np.asarray(s[key])), f"V1: the visual dataset's {key} is not the sample's"
print(f"V1: {len(s['qpos'])} frames, qpos/valids/terminals equal to the state sample's")
EOF
  [ "$(sha256sum "$main/probe/data/samples/humanoidmaze-medium-navigate-v0.npz" | cut -d' ' -f1)" = "$state_sha" ] \
    || { echo "V1: the shipped state sample is not sha256 $state_sha" >&2; exit 1; }
  sha256sum "$visual" | cut -d' ' -f1 > "$sharec"
  echo "$commit" > "$record"
  frozen_py -m probe sweep "$study/spec.toml" --dry-run
  frozen_py -m probe sweep "$study/spec-state.toml" --dry-run
  echo "V1 prepared: frozen code $commit, visual dataset $(cat "$sharec"); commit frozen-commit and dataset-sha256 now"
  exit 0
fi

[ -f "$record" ] && [ -f "$sharec" ] || { echo "V1: run 'run.sh prepare' and commit its two files first" >&2; exit 1; }
have="$(sha256sum "$visual" | cut -d' ' -f1)"
[ "$have" = "$(cat "$sharec")" ] || { echo "V1: $visual is $have, not the recorded $(cat "$sharec")" >&2; exit 1; }
mkdir -p runs/studies
echo "V1: frozen code $commit, dataset $have, $(date -u +%FT%TZ)"
workers="${V1_WORKERS:-1}"
for spec in spec.toml spec-state.toml; do
  frozen_py -m probe sweep "$study/$spec" --dry-run
  frozen_py -m probe sweep "$study/$spec" --workers "$workers" --device cpu --no-progress || true
done
n_done() { (grep -l '"status": "done"' "$study/$1"/*/seed*/trial.json 2>/dev/null || true) | wc -l; }
echo "V1: $(n_done trials) of 32 visual and $(n_done trials-state) of 8 state trials finished, $(date -u +%FT%TZ)"
[ "$(n_done trials)" -eq 32 ] && [ "$(n_done trials-state)" -eq 8 ] || exit 0
for s in 0 1 2 3 4 5 6 7; do
  for kind in visual state; do
    dest="runs/studies/v1-results/$kind/seed$s" keep="$study/neighbours/$kind/seed$s"
    [ -f "$keep/neighbours.json" ] && continue
    if [ "$kind" = visual ]; then
      args=(--env visual-humanoidmaze --out runs/studies/v1
            --methods carl,single-action-carl,multi-action-idm,single-action-idm,random,oracle)
    else
      args=(--env humanoidmaze --out runs/studies/v1-state --methods carl,random,oracle)
    fi
    frozen_py -m probe neighbours "${args[@]}" --reference backward-walk --top 30 --bin auto --references all \
      --seed "$s" --dest "$dest" --no-video --no-progress --device cpu > "runs/studies/v1-neighbours-$kind-$s.log"
    mkdir -p "$keep" && cp "$dest/neighbours.json" "$keep/neighbours.json"
  done
done
# The summary is read with the checkout's code, as studies/queue.sh reads its reports.
.venv/bin/python "$study/summarise.py" --root "$study/neighbours" --write
