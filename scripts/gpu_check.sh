#!/usr/bin/env bash
# The CUDA bench in fp32 and bf16 (a few minutes on one GPU): every Table 1 variant at ThreadNeedle's
# sizes, batch-1 latency, peak memory, roofline and an fp32 training step. Writes
# OUT/gpu_bench.csv and OUT/gpu_bench.md (default OUT=results) and prints the card's name.
# Set COMPILE=1 to add --runtime compile rows (the traced policy under torch.compile with freezing and
# CUDA graphs); PYTHON to pick
# the interpreter (default: .venv/bin/python if present, else python3).
set -euo pipefail
cd "$(dirname "$0")/.."
export MUJOCO_GL="${MUJOCO_GL:-egl}"
OUT="${OUT:-results}"
if [[ -z "${PYTHON:-}" ]]; then
    if [[ -x .venv/bin/python ]]; then PYTHON=.venv/bin/python; else PYTHON=python3; fi
fi

if ! "$PYTHON" -c "import sys, torch; sys.exit(0 if torch.cuda.is_available() else 1)" 2>/dev/null; then
    echo "gpu_check: CUDA is not available to $PYTHON (no GPU, no driver, or a CPU-only torch); run it on a machine with an NVIDIA GPU" >&2
    exit 2
fi
CARD="$("$PYTHON" -c "import torch; print(torch.cuda.get_device_name(0))")"
echo "gpu_check: $CARD (torch $("$PYTHON" -c "import torch; print(torch.__version__, 'CUDA', torch.version.cuda)"))"

mkdir -p "$OUT"
RUNTIMES=eager
if [[ "${COMPILE:-0}" == "1" ]]; then RUNTIMES=eager,compile; fi
"$PYTHON" -m vita_bench.cli bench --task ThreadNeedle --device cuda --precision fp32,bf16 --runtime "$RUNTIMES" \
    --out "$OUT/gpu_bench.csv"

"$PYTHON" - "$OUT/gpu_bench.csv" "$OUT/gpu_bench.md" <<'EOF'
import sys

import pandas as pd

from vita_bench.leaderboard.results import write_table

table = pd.read_csv(sys.argv[1])
cols = ["variant", "precision", "runtime", "params_m", "latency_ms", "head_latency_ms", "infer_mem_mib",
        "head_mib_read", "bandwidth_gbs", "roofline_ms", "roofline_x", "train_step_ms"]
write_table(table[cols].round(4), sys.argv[2], "md")
print(f"device: {table.device.iloc[0]}")
print(open(sys.argv[2]).read())
EOF
echo "gpu_check: wrote $OUT/gpu_bench.csv and $OUT/gpu_bench.md ($CARD)"
