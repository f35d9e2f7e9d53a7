#!/usr/bin/env bash
# Every GPU figure of BENCHMARKS.md in one bounded run (about 9 min on one H100), from the
# repository root on a machine with mujoco + mujoco-mjx 3.17.0 wheels in .whl/ (see
# BENCHMARKS.md "Running on a GPU machine"). Each step writes its own files under $OUT, is
# cut at its own time limit, and a failing step does not stop the others:
#   1. probe.json      where an MJX step's time goes (stages, solver iterations, unroll,
#                      CUDA-graph command buffers)                       [PROBE=1 to run]
#   2. bench.json      engine vs raw MJX and native at the paper's batches and at 16 k
#                      worlds, and what `auto` picks (the calibration it measures)
#   3. on_device.json  the on-device training program vs the host loop (lr-sweep size)
#   4. paper.json      `cpgjax paper --quick --backend auto` wall time, and what it chose
# Knobs: OUT (default ./gpu_out), PYTHON (default python3), PROBE=1, T_BENCH, T_TRAIN, T_PAPER.
set -u
PY=${PYTHON:-python3}
OUT=${OUT:-./gpu_out}
mkdir -p "$OUT"
if ls .whl/*.whl >/dev/null 2>&1; then
  "$PY" -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --upgrade \
    --target /tmp/site .whl/*.whl || exit 1
  export PYTHONPATH=/tmp/site:$PWD
fi
export MUJOCO_GL=disabled PYTHONUNBUFFERED=1 CPGJAX_CACHE=/tmp/cpgjax_cache
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv > "$OUT/gpu.txt" 2>&1
nproc >> "$OUT/gpu.txt"
LOG=$OUT/gpu.txt
# shellcheck source=benchmarks/step.sh
source benchmarks/step.sh
if [[ "${PROBE:-0}" == 1 ]]; then
  step probe "${T_PROBE:-540}" "$PY" benchmarks/gpu_probe.py --out "$OUT/probe.json"
fi
[[ -n "${SKIP_BENCH:-}" ]] || step bench "${T_BENCH:-200}" "$PY" -m cpgjax bench --backend mjx --backend native \
  --robot ghostdog --batch 560 16384 --seconds 1 --repeats 2 --json --partial "$OUT/bench.json"
step on_device "${T_TRAIN:-150}" "$PY" benchmarks/on_device.py --runs 56 --trials 4 \
  --seconds 2 --out "$OUT/on_device.json"
t0=$(date +%s)
step paper "${T_PAPER:-150}" "$PY" -m cpgjax paper --quick --backend auto --no-video \
  --no-checkpoints --out /tmp/paper_auto
echo "{\"backend\": \"auto\", \"wall_s\": $(($(date +%s) - t0))}" > "$OUT/paper.json"
cp /tmp/paper_auto/summary.json "$OUT/paper_summary.json" 2>/dev/null
cat "$OUT/gpu.txt"
exit 0
