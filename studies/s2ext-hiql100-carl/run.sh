#!/usr/bin/env bash
# Run (or resume) S2-ext: S2's seeds 0-7 (copied) plus seeds 8-15, from S2's frozen code (3e45456) and S2's dataset.
# Run from the main checkout:  bash studies/s2ext-hiql100-carl/run.sh   (background it: hours; resumable).
set -euo pipefail
main="$(cd "$(dirname "$0")/../.." && pwd)"
study="$main/studies/s2ext-hiql100-carl"
frozen="${STUDY_CODE:-$main/../study_code_3e45456}"
data="${S2_DATA:-$HOME/.cache/probe/data-s2}"
want=958d126fa4e92833194b03a0ebb929598bfb9feb1e9d15cfc6c9900bdf660648
py="$main/.venv/bin/python"
if [ ! -d "$frozen" ]; then
  git -C "$main" worktree add --detach "$frozen" 3e45456
  rm -rf "$frozen/studies" "$frozen/runs"
  ln -s "$main/studies" "$frozen/studies"
fi
[ -e "$frozen/runs" ] || ln -s "$main/runs" "$frozen/runs"
# 3e45456 has no probe/__main__.py (and main's imports another layout): call its cli directly.
frozen_probe() { (cd "$frozen" && PYTHONPATH="$frozen" MUJOCO_GL=egl PROBE_DATA="$data" "$py" -c \
  "import sys; from probe.cli import main; sys.argv = ['probe'] + sys.argv[1:]; sys.exit(main())" "$@"); }
if [ ! -f "$data/pointmaze-medium-navigate-v0.npz" ]; then
  mkdir -p "$data"
  # Generator version 1 (the frozen code's) routes its norm through OpenBLAS's ddot, whose kernel depends on the
  # CPU (studies/README.md, "Machines and datasets"); the Haswell kernel remakes S2's file on any x86-64 CPU
  # OpenBLAS can run it on (SkylakeX would remake S1's Intel file instead).
  OPENBLAS_CORETYPE=Haswell frozen_probe data generate pointmaze --out "$data" --no-progress
fi
have=$(sha256sum "$data/pointmaze-medium-navigate-v0.npz" | cut -d' ' -f1)
if [ "$have" != "$want" ]; then
  echo "S2-ext: this machine's dataset is $have, not S2's $want; a paired study never mixes datasets (run S2b instead)" >&2
  exit 1
fi
for arm in hiql-rep100 hiql+carl; do
  for s in 0 1 2 3 4 5 6 7; do
    src="$main/studies/s2-hiql100-carl/trials/$arm/seed$s" dst="$study/trials/$arm/seed$s"
    [ -d "$dst" ] || { mkdir -p "$(dirname "$dst")"; cp -r "$src" "$dst"; }
  done
done
mkdir -p "$main/runs/studies"
# Current code first: it refuses to overwrite a committed trial made under another key, and lists what would run.
(cd "$main" && PROBE_DATA="$data" "$py" -m probe sweep "$study/spec.toml" --dry-run)
frozen_probe sweep "$study/spec.toml" --workers 2 >> "$main/runs/studies/s2ext.log" 2>&1
