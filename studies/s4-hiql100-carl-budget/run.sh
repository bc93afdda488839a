#!/usr/bin/env bash
# Run (or resume) S4 (spec.toml) from its frozen code. Run from the main checkout, in the background (about a day of one core;
# resumable: rerun it in a new session and it skips the trials committed under trials/ and resumes the others from their
# checkpoints in runs/studies/s4):
#   nohup bash studies/s4-hiql100-carl-budget/run.sh > runs/studies/s4.log 2>&1 &
# Commit trials/ as trials finish (the sweep copies each finished trial's small files there):
#   git add studies/s4-hiql100-carl-budget/trials && git commit -m "S4: N of 16 trials finished (small files only)" -- studies/s4-hiql100-carl-budget/trials
set -euo pipefail
main="$(cd "$(dirname "$0")/../.." && pwd)"
cd "$main"
study=studies/s4-hiql100-carl-budget
py="$main/.venv/bin/python"
# The code: HEAD when this script first runs, recorded in frozen-commit (commit that file); every later run uses it.
record="$main/$study/frozen-commit"
if [ -f "$record" ]; then commit="$(cat "$record")"; else commit="$(git rev-parse HEAD)"; fi
frozen="${STUDY_CODE:-$main/../study_code_${commit:0:7}}"
[ -d "$frozen" ] || git worktree add --detach "$frozen" "$commit"
[ "$(git -C "$frozen" rev-parse HEAD)" = "$commit" ] || { echo "S4: $frozen is not at $commit" >&2; exit 1; }
# The frozen tree reads and writes the checkout's studies/ and runs/ and uses its venv (as studies/queue.sh). Every frozen
# command runs with the frozen tree as its working directory, so that `python -m` imports the frozen probe.
for d in studies runs .venv; do
  [ -L "$frozen/$d" ] || { rm -rf "${frozen:?}/$d"; ln -s "$main/$d" "$frozen/$d"; }
done
data="${PROBE_DATA:-$HOME/.cache/probe/data}"
frozen_py() { (cd "$frozen" && PYTHONPATH="$frozen" PROBE_DATA="$data" nice -n 15 "$py" "$@"); }
if [ ! -f "$record" ]; then
  # First run: the frozen commit's fast training tests must pass before it trains anything.
  frozen_py -m pytest -q -p no:cacheprovider tests/test_hiql.py -m "not slow"
  echo "$commit" > "$record"
fi
train="$data/pointmaze-medium-navigate-v0.npz" val="$data/pointmaze-medium-navigate-v0-val.npz"
[ -f "$train" ] || frozen_py -m probe data generate pointmaze --workers 1 --no-progress
want_train=79dbbb5489b82ac76f84e81c750cc79ac0b6a566f887d648dc1d7e26675382f5
want_val=24c103a2c65fcbd00b8fedf6d792c2581f5e689c7be626cb3e5e8e0f5fee9ac1
have_train="$(sha256sum "$train" | cut -d' ' -f1)" have_val="$(sha256sum "$val" | cut -d' ' -f1)"
if [ "$have_train" != "$want_train" ] || [ "$have_val" != "$want_val" ]; then
  echo "S4: this machine's dataset is $have_train / $have_val, not the pre-registered $want_train / $want_val;" \
       "a paired study never mixes datasets (studies/README.md, 'Machines and datasets')" >&2
  exit 1
fi
mkdir -p runs/studies
echo "S4: frozen code $commit ($frozen), dataset $have_train, $(date -u +%FT%TZ)"
# Lists what would run and refuses to overwrite a committed trial made under another key.
frozen_py -m probe sweep "$study/spec.toml" --dry-run
frozen_py -m probe sweep "$study/spec.toml" --workers 1 --device cpu --no-progress || true
done_trials=$( (grep -l '"status": "done"' "$study"/trials/*/seed*/trial.json 2>/dev/null || true) | wc -l)
echo "S4: $done_trials of 16 trials finished, $(date -u +%FT%TZ)"
if [ "$done_trials" -eq 16 ]; then
  # The reports are read with the checkout's code (the latest reader), as studies/queue.sh does; trend.py imports no probe.
  .venv/bin/python -m probe report "$study/trials" --spec "$study/spec.toml" --dest "$study" > "$study/report-stdout.txt"
  .venv/bin/python "$study/trend.py" > "$study/trend.txt"
fi
