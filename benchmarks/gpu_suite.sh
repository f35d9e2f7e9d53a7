#!/usr/bin/env bash
# GPU benchmark suite for BENCHMARKS.md: MJX engine vs raw mjx.step scan, batch scaling,
# compile seconds, optional MuJoCo Warp, optional multi-GPU sharding, optional `cpgjax paper`.
#
# Run from the repository root on the GPU machine (mujoco + mujoco-mjx 3.17.0 installed, see
# BENCHMARKS.md):
#
#     OUT=/some/dir bash benchmarks/gpu_suite.sh
#
# Every step writes its own JSON file under $OUT (so a step cut short loses only itself), its
# stderr to $OUT/<step>.err, and is bounded by the time left in SUITE_BUDGET_S (default 360 s,
# ~6 min on an H100; steps are in priority order, the tail is skipped when time runs out).
# A failing step is reported and the suite goes on. Environment knobs:
#   PYTHON          interpreter (default: python)
#   SUITE_BUDGET_S  total seconds for the bench steps (default 360)
#   SUITE_SMOKE=1   plumbing check on a CPU: native backend, tiny batches, 0.1 s episodes
#   RUN_PAPER=1     afterwards, time `cpgjax paper` (its own limit PAPER_TIMEOUT_S, default 540;
#                   PAPER_ARGS, default "--backend mjx")
# Compile seconds are only meaningful on a fresh process without a persistent JAX
# compilation cache: this script does not enable one.
set -u

PY=${PYTHON:-python}
OUT=${OUT:-./bench_out}
BUDGET=${SUITE_BUDGET_S:-360}
mkdir -p "$OUT"
START=$(date +%s)
BENCH=("$PY" -m cpgjax bench --backend mjx --json)
# batch lists and episode seconds of steps 1-4
B_RATIO="10 4096 65536"
B_SCALE="100 400 1024 8192 16384"
B_WARP="4096"
B_SHARD="16384 65536"
SECS=1
if [[ "${SUITE_SMOKE:-0}" == 1 ]]; then
  BENCH=("$PY" -m cpgjax bench --backend native --json)
  B_RATIO="2 3" B_SCALE="4" B_WARP="2" B_SHARD="2" SECS=0.1
fi

left() { echo $((BUDGET - ($(date +%s) - START))); }

# step NAME CAP_S ARGS... : run one `cpgjax bench` invocation into $OUT/NAME.json
step() {
  local name=$1 cap=$2
  shift 2
  local t
  t=$(left)
  ((t > cap)) && t=$cap
  if ((t < 20)); then
    echo "[skip] $name: $(left) s of the suite budget left" | tee -a "$OUT/suite.log"
    return 0
  fi
  echo "[run ] $name (limit ${t}s): ${BENCH[*]} $*" | tee -a "$OUT/suite.log"
  local t0=$(date +%s)
  # --partial keeps the rows finished so far in $OUT/NAME.json if the step is cut short
  timeout --signal=INT --kill-after=10 "$t" "${BENCH[@]}" "$@" --partial "$OUT/$name.json" \
    >/dev/null 2>"$OUT/$name.err"
  local rc=$?
  echo "[done] $name rc=$rc in $(($(date +%s) - t0)) s" | tee -a "$OUT/suite.log"
  ((rc != 0)) && tail -n 3 "$OUT/$name.err" | sed 's/^/       /' | tee -a "$OUT/suite.log"
  return 0
}

{
  echo "# $(date -u +%FT%TZ) $(hostname)"
  nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader 2>&1
  "$PY" -c "import sys, jax, mujoco; print(sys.version.split()[0], 'jax', jax.__version__, jax.devices(), 'mujoco', mujoco.__version__)" 2>&1
} | tee "$OUT/suite.log"

N_GPU=$("$PY" -c "import jax; print(sum(d.platform == 'gpu' for d in jax.devices()))" 2>/dev/null || echo 0)

# 1. Engine vs raw (ratio, compile s) at small / medium / large batch, both robots. Episodes
#    are short so that the 65536-world calls stay at a few seconds each (MJX on one GPU:
#    ~1-3 M steps/s at large batch).
for robot in ghostdog nao; do
  # shellcheck disable=SC2086
  step "ratio_$robot" 110 --robot $robot --batch $B_RATIO --seconds $SECS --repeats 2
done

# 2. Batch scaling of the engine alone (one compilation per size, no raw baseline).
for robot in ghostdog nao; do
  # shellcheck disable=SC2086
  step "scaling_$robot" 75 --robot $robot --batch $B_SCALE --seconds $SECS --repeats 1 --no-raw
done

# 3. MuJoCo Warp as the MJX implementation, only where `import warp` works.
if "$PY" -c "import warp, mujoco_warp" >/dev/null 2>&1; then
  # shellcheck disable=SC2086
  step warp 120 --robot ghostdog --robot nao --batch $B_WARP --seconds $SECS --repeats 2 --impl warp
else
  echo "[skip] warp: import warp / mujoco_warp failed" | tee -a "$OUT/suite.log"
fi

# 4. Multi-GPU: the batch sharded over every GPU (cpgjax.physics.sharding); raw stays on one GPU, so
#    its ratio is the speed-up over one device.
if ((N_GPU > 1)); then
  # shellcheck disable=SC2086
  step sharded 150 --robot ghostdog --robot nao --batch $B_SHARD --seconds $SECS --repeats 2 \
    --shard
else
  echo "[skip] sharded: $N_GPU GPU(s)" | tee -a "$OUT/suite.log"
fi

echo "bench steps: $(($(date +%s) - START)) s of ${BUDGET} s" | tee -a "$OUT/suite.log"

# All rows of the steps that finished, in one document: $OUT/bench_gpu.json.
"$PY" - "$OUT" <<'PYEOF' 2>&1 | tee -a "$OUT/suite.log"
import json, pathlib, sys
out = pathlib.Path(sys.argv[1])
doc = {"machine": None, "rows": [], "steps": {}}
for name in ("ratio_ghostdog", "ratio_nao", "scaling_ghostdog", "scaling_nao", "warp", "sharded"):
    path = out / f"{name}.json"
    try:
        part = json.loads(path.read_text())
    except (OSError, ValueError):
        doc["steps"][name] = "missing or incomplete"
        continue
    doc["machine"] = doc["machine"] or part["machine"]
    doc["steps"][name] = len(part["rows"])
    for row in part["rows"]:
        doc["rows"].append({"step": name, **row})
(out / "bench_gpu.json").write_text(json.dumps(doc, indent=2) + "\n")
print("bench_gpu.json:", len(doc["rows"]), "rows;", doc["steps"])
PYEOF

# 5. Optional: wall time of the whole paper run on this GPU.
if [[ "${RUN_PAPER:-0}" == 1 ]]; then
  t0=$(date +%s)
  # shellcheck disable=SC2086
  timeout --signal=INT "${PAPER_TIMEOUT_S:-540}" "$PY" -m cpgjax paper \
    --out "$OUT/paper" ${PAPER_ARGS:---backend mjx} >"$OUT/paper.log" 2>&1
  rc=$?
  echo "paper rc=$rc wall_s=$(($(date +%s) - t0)) args=${PAPER_ARGS:---backend mjx}" |
    tee -a "$OUT/suite.log" "$OUT/paper_time.txt"
fi
ls -l "$OUT" | tee -a "$OUT/suite.log"
