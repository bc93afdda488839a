#!/usr/bin/env bash
# The studies still to run (issue 26), one after the other, each resumable: rerun this script in a new session and
# every study skips its finished trials (committed under studies/<id>/trials) and resumes its unfinished ones.
# Run from the main checkout, in the background:  nohup bash studies/queue.sh > runs/studies/queue.log 2>&1 &
# Commit studies/<id>/trials as trials finish (the sweeps copy each finished trial's small files there).
#   S2-ext finished in session 11 (studies/s2ext-hiql100-carl/run.sh reruns it: S2's frozen code 3e45456 and dataset).
#   1. U2: 4 encoders x 3 seeds at 17,000 x 256, then probe umap over 5 UMAP seeds and the U2 reading
#      (its runs live in runs/u2, not in git: it goes first, so that it finishes in the session that starts it;
#      finished 2026-12-23, skipped while its reading.txt is committed)
#   2. S3: the imbalanced dataset (filtered from the version-2 default dataset), HIQL vs HIQL+CARL, 8 seeds
#      (commits trial by trial, so a session that ends mid-way loses only the trials then running; finished
#      2026-12-23, skipped while its reading.txt is committed)
#   3. S1b: HGCBC rep_dim 100 vs HGCBC+CARL, 16 seeds (finished 2026-12-23, skipped while its reading.txt is committed)
# All of issue 26's studies have finished: with the committed files the script only makes the frozen worktree.
# All three run from code frozen at 9c49de1 (the filter fix of S3's amendment, studies/s3-imbalance75/AMENDMENT.md;
# no trial of theirs had trained before it; a worktree beside the checkout, made here if absent), so that later
# commits to main cannot reach a running study. The trial records name that commit (trial.json's "code").
set -euo pipefail
main="$(cd "$(dirname "$0")/.." && pwd)"
cd "$main"
frozen="${STUDY_CODE_2:-$main/../study_code_9c49de1}"
[ -d "$frozen" ] || git -C "$main" worktree add --detach "$frozen" 9c49de1
# The frozen tree reads and writes the checkout's studies/ and runs/ and uses its venv. Every frozen command runs
# with the frozen tree as its working directory: `python -m` puts the working directory first on sys.path, ahead
# of PYTHONPATH, so from the checkout it would import the checkout's probe (S3's seed-0 trials did; trial.json's
# "code" shows it).
for d in studies runs .venv; do
  [ -L "$frozen/$d" ] || { rm -rf "${frozen:?}/$d"; ln -s "$main/$d" "$frozen/$d"; }
done
frozen_probe() { (cd "$frozen" && PYTHONPATH="$frozen" nice -n 10 "$main/.venv/bin/python" -m probe "$@"); }
# Reports are read with the checkout's code (the latest reader: it adds, e.g., the design's power), not the frozen one.
report() { (cd "$main" && .venv/bin/python -m probe report "studies/$1/trials" --spec "studies/$1/spec.toml" \
  --dest "studies/$1" > "studies/$1/report-stdout.txt"); }
mkdir -p runs/studies
# U2 finished on 2026-12-23 (its reading is committed); its runs are not in git, so on a fresh machine run.sh would
# train them again and replace the committed measurement. It runs only when its reading is absent.
[ -f studies/u2-umap-symmetric/reading.txt ] ||
  (cd "$frozen" && PYTHONPATH="$frozen" nice -n 10 bash "$frozen/studies/u2-umap-symmetric/run.sh")
# S3 finished on 2026-12-23 (its reading is committed): a rerun would skip every trial but overwrite the sweep record of
# the run that finished it (trials/sweep-*.json: 11 skipped, 5 ran) with a no-op's. It runs only when its reading is absent.
[ -f studies/s3-imbalance75/reading.txt ] ||
  { { [ -f ~/.cache/probe/data/pointmaze-medium-navigate-v0-imbalance75.npz ] ||
      frozen_probe data filter pointmaze --imbalance 75; } &&
    frozen_probe sweep studies/s3-imbalance75/spec.toml --workers 2 >> runs/studies/s3.log 2>&1 && report s3-imbalance75; }
# S1b finished on 2026-12-23 (its reading is committed), skipped for the same reason as S3.
[ -f studies/s1b-hgcbc100-carl/reading.txt ] ||
  { frozen_probe sweep studies/s1b-hgcbc100-carl/spec.toml --workers 2 >> runs/studies/s1b.log 2>&1 &&
    report s1b-hgcbc100-carl; }
