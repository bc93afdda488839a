#!/usr/bin/env bash
# One command for a machine with a GPU (about 5-8 minutes): is probe ready for it, and how fast is it?
#
#   bash bench/device_check.sh            # on the GPU machine (needs torch with CUDA: PYTHON=... to pick one)
#   bash bench/device_check.sh --dry-run  # the same steps on the CPU, tiny sizes, no compiled rows unless
#                                         # DEVICE_CHECK_COMPILE=1 (inductor's CPU compile takes minutes)
#                                         # (tests/test_device.py runs it)
#
# Prints the device, torch and CUDA versions, then one table:
#   - steps/s of CARL and HIQL+CARL at batch 1024 in fp32 (TF32 matmuls), bf16 autocast and torch.compile;
#   - 8 seeds vectorised (probe.training.seed_stack) vs 1, in seed-steps/s;
#   - the peak GPU memory of each row;
#   - a 2,000-step HIQL+CARL run (probe train --device cuda) that `probe eval` then evaluates;
#   - the paper's budget (1M steps x batch 1024 x 8 seeds) projected from the measured rates.
# Works in a temporary directory (PROBE_DATA too: ~/.cache/probe is never touched) and generates a
# small pointmaze dataset there (no network). Writes the table to $OUT/device_table.md when OUT is set.
set -euo pipefail
cd "$(dirname "$0")/.."

DRY=0
if [[ "${1:-}" == "--dry-run" ]]; then DRY=1; fi
if [[ -z "${PYTHON:-}" ]]; then
  if [[ -x .venv/bin/python ]]; then PYTHON=.venv/bin/python; else PYTHON=python3; fi
fi
if (( DRY )); then
  DEVICE=cpu BATCH=64 STEPS=3 RUN_STEPS=20 GEN_EPISODES=12 EVAL_EPISODES=1 NSEEDS=2
  MODES="fp32,bf16${DEVICE_CHECK_COMPILE:+,compiled}"
else
  DEVICE=cuda BATCH=1024 STEPS=100 RUN_STEPS=2000 GEN_EPISODES=200 EVAL_EPISODES=2 NSEEDS=8
  MODES="fp32,bf16,compiled"
fi
WORK="$(mktemp -d -t probe-device-check-XXXXXX)"
trap 'rm -rf "$WORK"' EXIT
export PROBE_DATA="$WORK/data"
TABLE="$WORK/device_table.md"
START=$(date +%s)

echo "== device"
"$PYTHON" - "$DEVICE" <<'EOF'
import sys, platform, torch
device = sys.argv[1]
print(f"python {platform.python_version()}, torch {torch.__version__}, CUDA {torch.version.cuda}, "
      f"cudnn {torch.backends.cudnn.version() if torch.cuda.is_available() else None}")
if device == "cuda":
    if not torch.cuda.is_available():
        sys.exit("device_check: torch sees no CUDA device (install a CUDA build of torch, or use --dry-run)")
    p = torch.cuda.get_device_properties(0)
    print(f"device: {p.name}, {p.total_memory / 2**30:.0f} GiB, compute capability {p.major}.{p.minor}")
else:
    print(f"device: cpu ({torch.get_num_threads()} threads), dry run")
EOF

echo "== dataset: pointmaze, $GEN_EPISODES episodes, generated into $WORK/gen"
"$PYTHON" -m probe data generate pointmaze --episodes "$GEN_EPISODES" --out "$WORK/gen" --no-progress >/dev/null
DATA="$WORK/gen/pointmaze-medium-navigate-v0.npz"

echo "== throughput (batch $BATCH, $STEPS timed steps per row)"
"$PYTHON" - "$DEVICE" "$BATCH" "$STEPS" "$DATA" "$TABLE" "$NSEEDS" "$MODES" <<'EOF'
import sys, time
sys.path.insert(0, "bench")
import torch
from vectorize import time_vectorised

device, batch, steps, data, table, nseeds = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), sys.argv[4], sys.argv[5], int(sys.argv[6])
modes = sys.argv[7].split(",")
cuda = device == "cuda"
name = torch.cuda.get_device_name(0) if cuda else "cpu (dry run)"
lines = [f"device {name}, torch {torch.__version__}, CUDA {torch.version.cuda}, batch {batch}, "
         f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}", "",
         "| kind | mode | seeds | seed-steps/s | peak GPU MiB |", "|---|---|---|---|---|"]
rates = {}

def row(kind, mode, n):
    if cuda:
        torch.cuda.empty_cache()
        torch.cuda.reset_peak_memory_stats()
    try:
        rate = time_vectorised(kind, n, batch, steps, device, precision="bf16" if mode == "bf16" else "fp32",
                               compiled=mode == "compiled", data_path=data)
        text = f"{rate:.1f}"
    except Exception as exc:  # a mode that fails here is reported, not fatal (e.g. no compiler for inductor)
        rate, text = None, f"failed: {type(exc).__name__}: {str(exc).splitlines()[0][:80] if str(exc) else ''}"
    peak = f"{torch.cuda.max_memory_allocated() / 2**20:.0f}" if cuda else "-"
    rates[(kind, mode, n)] = rate
    lines.append(f"| {kind} | {mode} | {n} | {text} | {peak} |")
    print(lines[-1], flush=True)

for kind in ("carl", "hiql+carl"):
    for mode in modes:
        row(kind, mode, 1)
    row(kind, "fp32", nseeds)
lines.append("")
for kind in ("carl", "hiql+carl"):
    one, many = rates[(kind, "fp32", 1)], rates[(kind, "fp32", nseeds)]
    if one and many:
        lines.append(f"- {kind}: {nseeds} seeds vectorised = {many / one:.2f}x the seed-steps/s of one seed")
        best = max(r for (k, _, n), r in rates.items() if k == kind and n == 1 and r)
        hours_vec = 1e6 * 8 / many / 3600 if nseeds == 8 else None
        hours_one = 1e6 * 8 / best / 3600
        lines.append(f"  paper budget (1M steps x 8 seeds at batch {batch}): {hours_one:.1f} h one seed after another "
                     f"at the best single-seed mode" + (f", {hours_vec:.1f} h as 8 vectorised seeds (fp32)" if hours_vec else ""))
open(table, "w").write("\n".join(lines) + "\n")
EOF

echo "== a $RUN_STEPS-step HIQL+CARL run on $DEVICE, then probe eval ($EVAL_EPISODES episodes per task)"
"$PYTHON" -m probe train --agent hiql+carl --dataset "$DATA" --steps "$RUN_STEPS" --batch-size "$BATCH" \
  --device "$DEVICE" --out "$WORK/runs" --no-progress | tail -3
RUN="$(dirname "$(find "$WORK/runs" -name checkpoint.pt | head -1)")"
"$PYTHON" -m probe eval "$RUN" --episodes "$EVAL_EPISODES" --no-progress | tail -4
RUN_ROW="$("$PYTHON" -c "import json,sys; r=[json.loads(l) for l in open(sys.argv[1])][-1]; print(f\"{r['step']} steps in {r['wall_s']:.0f} s, val loss {r['val_loss']:.3f}\")" "$RUN/metrics.jsonl")"
echo "- probe train --agent hiql+carl --device $DEVICE: $RUN_ROW; probe eval: ok" >> "$TABLE"
echo "- device_check wall time: $(( $(date +%s) - START )) s" >> "$TABLE"

echo "== table"
cat "$TABLE"
if [[ -n "${OUT:-}" ]]; then
  mkdir -p "$OUT"
  cp "$TABLE" "$OUT/device_table.md"
  echo "wrote $OUT/device_table.md"
fi
