#!/usr/bin/env bash
# N1's secondary 4 (ablations) and 5 (data size), studies/n1-neighbours.md: train CARL and the three ablations
# (seeds 0-2) and CARL seed 0 on the sample's first 10 and 20 trajectories, with a copy every 250 steps, two at a
# time, then the neighbour searches at each run's validation-best step. Run from the main checkout, in the background:
#   bash studies/n1-neighbours/run.sh      (a finished stage is not retrained: train_method resumes from the checkpoint)
# The results (n1.json, each search's neighbours.json, the stdout) are copied to studies/n1-neighbours/.
set -euo pipefail
cd "$(dirname "$0")/../.."
HERE=studies/n1-neighbours
mkdir -p runs/n1
STAGES=250,500,750,1000,1250,1500,1750,2000,2250,2500,2750,3000
DATA="${PROBE_DATA:-$HOME/.cache/probe/data}"
for n in 10 20; do
    [ -f "$DATA/humanoidmaze-medium-navigate-v0-first$n.npz" ] || .venv/bin/probe data filter humanoidmaze --trajectories $n
done
{
    for m in carl single-action-carl multi-action-idm single-action-idm; do
        for s in 0 1 2; do echo "--method $m --seed $s"; done
    done
    for n in 10 20; do echo "--seed 0 --dataset $DATA/humanoidmaze-medium-navigate-v0-first$n.npz --name carl-first$n"; done
} | xargs -P 2 -L 1 sh -c 'nice -n 10 .venv/bin/python '$HERE'/train.py --stages '$STAGES' "$@" >> runs/n1/train.log 2>&1' _
nice -n 10 .venv/bin/python $HERE/run_neighbours.py --settings ablations,data-size > runs/n1/neighbours-ext.log 2>&1
cp runs/n1/results/n1.json $HERE/
for f in runs/n1/results/ablations/seed*/neighbours.json runs/n1/results/data-size-first*/seed*/neighbours.json; do
    [ -f "$f" ] || continue  # each search's neighbours.json, not its replays
    dest=$HERE/${f#runs/n1/results/}
    mkdir -p "$(dirname "$dest")" && cp "$f" "$dest"
done
cp runs/n1/neighbours-ext.log $HERE/neighbours-ext-stdout.txt
grep -v "^note:" runs/n1/train.log > $HERE/train-stdout.txt || true
