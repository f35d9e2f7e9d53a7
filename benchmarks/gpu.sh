#!/usr/bin/env bash
# Every GPU figure of BENCHMARKS.md's target table in one bounded run (10 min at most with the
# default STEPS), from the repository root on an NVIDIA machine with Python 3.12 and JAX but no
# package index. What it needs (BENCHMARKS.md "Running on a GPU machine"):
#   .whl/     the cp312 wheels (mujoco, mujoco-mjx, evosax, typer, ...), installed into $SITE;
#   $PARTS    warp-lang 1.20.1 in parts (warp_py.tar.xz, warpso.xz.part00..),
#             reassembled into $SITE; default .wparts/, or /tmp/wparts where parts were staged.
# Steps (STEPS, space-separated; each cut at its own limit; a failing step does not stop the
# others; every JSON lands in $OUT with a "machine" field naming the GPU and cores):
#   warp     which MuJoCo Warp graph mode runs (default, then warp_staged, then none); the first
#            that runs is used by every later step (CPGJAX_WARP_GRAPH_MODE)
#   bench    bench_<gpu>_warp.json: engine vs raw on MuJoCo Warp, GhostDog 10/1024/16384 and NAO
#            10/1024 worlds; bench_<gpu>_native.json and bench_<gpu>_jax.json beside it
#   paper    paper_<gpu>.json: `cpgjax paper --backend auto` at full size (placement plan, wall),
#            then paper_<gpu>_second.json: the same machine again (calibration cached)
#   arena    arena_<gpu>_es16384.json: OpenES + CMA-ES + SNES at H = 16384 ($ARENA_TRIALS trials)
#   gait     arena_<gpu>_openes_gait.json: OpenES at H = 16384 until the trial budget, for the
#            time to reach the 2-core arena's best mean distance (benchmarks/time_to_gait.py)
#   latency  latency_<gpu>_<mode>.json: engine-only µs per step at 10 and 1024 worlds, both
#            robots, under each CUDA-graph capture mode (warp, warp_staged, warp_staged_ex, jax)
#   floor    floor_<gpu>.json: MuJoCo Warp's own graph against MJX's JAX loop per physics step
#            (benchmarks/warp_floor.py), then latency_<gpu>_<knob>.json: the engine with its
#            scan unrolled 4x (CPGJAX_SCAN_UNROLL), with XLA's CUDA graphs for every size
#            (--xla_gpu_graph_min_graph_size=1), and both
#   wide     paper_<gpu>_wide30.json: `cpgjax paper --seeds-per-condition 30`
#   rlbench  rl_<gpu>_throughput.json: closed-loop PPO env steps/s on MuJoCo Warp at
#            $RL_ENVS envs (benchmarks/rl_throughput.py)
#   rl       rl_<gpu>_gallop.json: `cpgjax rl gallop --backend mjx --mjx-impl warp --envs
#            $RL_TRAIN_ENVS` with the defaults, trained for $RL_TRAIN_S s (the target:
#            >= 5.41 m within 120 s)
#   rl5      rl_<gpu>_seeds5.json: the same for 5 seeds as one batch, $RL5_TRAIN_S s (the
#            target: mean >= 5.41 m within 5 min, compilation included); the rl steps need
#            the brax, jaxopt and ml-collections wheels (tools/gpu-kit.sh) in .whl/
#   rlcomp   rlcomp_<gpu>.tar.gz: experiments/rl_comparison.py (issue 37's arms): the PPO arms
#            on MuJoCo Warp, the episodic arms read back from docs/results/rl/arms/ (those
#            missing, or all with RLCOMP_REUSE=0, trained on native), the hard suite on native
#            MuJoCo (a cut run keeps the arms done: comparison.json is written after each);
#            comparison.json,
#            comparison.md, curves.png and the arms' folders in one file, comparison.json
#            also as rlcomp_<gpu>.json. Knobs: T_RLCOMP (540), RLCOMP_ENVS (128 PPO envs per
#            seed), RLCOMP_TRAIN_S (60 s of training at most per PPO arm), RLCOMP_ARGS
# Knobs: OUT (default ./gpu_out), PYTHON, SITE (/tmp/site), PARTS, STEPS (default
# "warp bench paper arena"), ARENA_TRIALS (5), GAIT_TRIALS (40), T_* per-step limits (s),
# BENCH_NAO=0 / BENCH_NATIVE=0 (skip those bench rows), PAPER_RUNS (default "first second"),
# RL_ENVS (1024,4096,16384), RL_TRAIN_ENVS (4096), RL_STEPS (400000000: the time limit ends
# the run first), RL_TRAIN_S (120), RL5_TRAIN_S (170: the 5-seed run's training time, so that
# compilation, evaluation and writing fit its 5 minutes).
set -u
PY=${PYTHON:-python3}
OUT=${OUT:-./gpu_out}
SITE=${SITE:-/tmp/site}
PARTS=${PARTS:-.wparts}
STEPS=${STEPS:-warp bench paper arena}
mkdir -p "$OUT" "$SITE"
if ls .whl/*.whl >/dev/null 2>&1 && [[ ! -d $SITE/mujoco ]]; then
  "$PY" -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --upgrade \
    --target "$SITE" .whl/*.whl || exit 1
fi
if [[ ! -f $SITE/warp/bin/warp.so && -f $PARTS/warpso.xz.part00 ]]; then
  tar -xJf "$PARTS/warp_py.tar.xz" -C "$SITE" || exit 1
  mkdir -p "$SITE/warp/bin"
  cat "$PARTS"/warpso.xz.part0* | xz -d -T0 > "$SITE/warp/bin/warp.so" || exit 1
fi
export PYTHONPATH=$SITE:$PWD MUJOCO_GL=disabled PYTHONUNBUFFERED=1 WARP_CACHE_PATH=/tmp/warp_cache
export CPGJAX_CACHE=${CPGJAX_CACHE:-/tmp/cpgjax_cache}
gpu=$(nvidia-smi --query-gpu=name --format=csv,noheader 2>/dev/null | head -1)
tag=$(echo "${gpu:-cpu}" | tr 'A-Z' 'a-z' | sed -E 's/nvidia //; s/[^a-z0-9]+/_/g; s/_+$//' | cut -d_ -f1)
MACHINE="${gpu:-no GPU}, $(nproc) CPU cores"
LOG=$OUT/gpu.txt
{ nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv; echo "$MACHINE"; } > "$LOG" 2>&1
# shellcheck source=benchmarks/step.sh
source benchmarks/step.sh
stamp() {  # stamp FILE [KEY=VALUE ...]: add "machine" (and the given fields) to a JSON file
  "$PY" - "$MACHINE" "$@" <<'EOF'
import json, sys
machine, path, *kv = sys.argv[1:]
try:
    doc = json.load(open(path))
except (OSError, ValueError):
    sys.exit(0)
doc = doc if isinstance(doc, dict) else {"rows": doc}
doc["machine_name"] = machine
if not isinstance(doc.get("machine"), str):
    doc["machine_info"] = doc.get("machine")
    doc["machine"] = machine
for item in kv:
    k, v = item.split("=", 1)
    try:
        doc[k] = json.loads(v)
    except ValueError:
        doc[k] = v
json.dump(doc, open(path, "w"), indent=1)
EOF
}
has() { [[ " $STEPS " == *" $1 "* ]]; }
bench=("$PY" -m cpgjax bench --seconds 1 --repeats 2 --json)

if has warp; then
  for mode in "" warp_staged none; do
    CPGJAX_WARP_GRAPH_MODE=$mode step "warp_${mode:-default}" "${T_WARP:-120}" "${bench[@]}" \
      --backend mjx --impl warp --robot ghostdog --batch 16 --partial "$OUT/warp_${mode:-default}.json"
    if grep -q '"engine_steps_per_s"' "$OUT/warp_${mode:-default}.json" 2>/dev/null \
       && tail -n 1 "$LOG" | grep -q "exit 0"; then
      export CPGJAX_WARP_GRAPH_MODE=$mode; break
    fi
  done
  echo "${CPGJAX_WARP_GRAPH_MODE:-}" > /tmp/cpgjax_graph_mode
elif [[ -f /tmp/cpgjax_graph_mode ]]; then  # chosen by an earlier run on this machine
  export CPGJAX_WARP_GRAPH_MODE=$(cat /tmp/cpgjax_graph_mode)
fi
echo "graph mode used: ${CPGJAX_WARP_GRAPH_MODE:-default}" | tee -a "$LOG"
if has bench; then
  f=$OUT/bench_${tag}_warp.json
  step bench_warp "${T_BENCH:-200}" "${bench[@]}" --backend mjx --impl warp --robot ghostdog \
    --batch 10 1024 16384 --partial "$f"
  [[ ${BENCH_NAO:-1} == 1 ]] && step bench_warp_nao "${T_BENCH_NAO:-90}" "${bench[@]}" --backend mjx --impl warp --robot nao \
    --batch 10 1024 --partial "$OUT/bench_${tag}_warp_nao.json"
  [[ ${BENCH_NATIVE:-1} == 1 ]] && step bench_native "${T_NATIVE:-60}" "${bench[@]}" --backend native --robot ghostdog \
    --batch 10 1024 16384 --partial "$OUT/bench_${tag}_native.json"
  for g in "$f" "$OUT/bench_${tag}_warp_nao.json" "$OUT/bench_${tag}_native.json"; do stamp "$g"; done
fi
if has paper; then
  for run in ${PAPER_RUNS:-first second}; do
    rm -rf "/tmp/paper_$run"
    t0=$(date +%s)
    step "paper_$run" "$([[ $run == first ]] && echo "${T_PAPER:-260}" || echo "${T_PAPER2:-150}")" "$PY" -m cpgjax paper --backend auto --no-video \
      --no-checkpoints --out "/tmp/paper_$run"
    name=paper_${tag}$([[ $run == second ]] && echo _second)
    cp "/tmp/paper_$run/summary.json" "$OUT/$name.json" 2>/dev/null \
      && stamp "$OUT/$name.json" backend=auto "command_wall_s=$(($(date +%s) - t0))"
    [[ -f /tmp/paper_$run/report.md ]] && cp "/tmp/paper_$run/report.md" "$OUT/${name}_report.md"
  done
fi
if has arena; then
  step arena "${T_ARENA:-150}" "$PY" -m cpgjax arena gallop --learners openes,cmaes,snes \
    --rollouts 16384 --seeds 1 --trials "${ARENA_TRIALS:-5}" --backend mjx --out /tmp/arena_es
  cp /tmp/arena_es/arena.json "$OUT/arena_${tag}_es16384.json" 2>/dev/null \
    && stamp "$OUT/arena_${tag}_es16384.json" rollouts=16384
fi
if has gait; then
  step gait "${T_GAIT:-300}" "$PY" -m cpgjax arena gallop --learners openes --rollouts 16384 \
    --seeds 1 --trials "${GAIT_TRIALS:-40}" --backend mjx --out /tmp/arena_gait
  cp /tmp/arena_gait/arena.json "$OUT/arena_${tag}_openes_gait.json" 2>/dev/null \
    && stamp "$OUT/arena_${tag}_openes_gait.json" rollouts=16384
fi
if has latency; then  # per-step latency at small batches under each CUDA-graph capture mode
  for mode in warp warp_staged warp_staged_ex jax; do
    CPGJAX_WARP_GRAPH_MODE=$mode step "latency_$mode" "${T_LATENCY:-90}" "${bench[@]}" \
      --backend mjx --impl warp --robot ghostdog --robot nao --batch 10 1024 --no-raw \
      --partial "$OUT/latency_${tag}_$mode.json"
    stamp "$OUT/latency_${tag}_$mode.json" "graph_mode=\"$mode\""
  done
fi
if has floor; then  # where a small batch's step time goes, and the engine under each latency knob
  step floor "${T_FLOOR:-180}" "$PY" benchmarks/warp_floor.py --robot ghostdog --robot nao \
    --batch 10 1024 --out "$OUT/floor_${tag}.json"
  stamp "$OUT/floor_${tag}.json"
  for knob in unroll4 cmdbuf unroll4_cmdbuf; do
    (
      [[ $knob == unroll4* ]] && export CPGJAX_SCAN_UNROLL=4
      [[ $knob == *cmdbuf ]] && export XLA_FLAGS="${XLA_FLAGS:-} --xla_gpu_graph_min_graph_size=1"
      step "latency_$knob" "${T_LATENCY:-90}" "${bench[@]}" --backend mjx --impl warp \
        --robot ghostdog --robot nao --batch 10 1024 --no-raw --partial "$OUT/latency_${tag}_$knob.json"
    )
    stamp "$OUT/latency_${tag}_$knob.json" "knob=\"$knob\""
  done
fi
if has wide; then
  rm -rf /tmp/paper_wide
  t0=$(date +%s)
  step wide "${T_WIDE:-560}" "$PY" -m cpgjax paper --backend auto --seeds-per-condition 30 \
    --no-video --no-checkpoints --out /tmp/paper_wide
  cp /tmp/paper_wide/summary.json "$OUT/paper_${tag}_wide30.json" 2>/dev/null \
    && stamp "$OUT/paper_${tag}_wide30.json" backend=auto "command_wall_s=$(($(date +%s) - t0))"
fi
if has rlbench; then  # closed-loop PPO (cpgjax rl) throughput on MuJoCo Warp
  step rl_throughput "${T_RL_BENCH:-300}" "$PY" benchmarks/rl_throughput.py --backends mjx \
    --mjx-impl warp --envs "${RL_ENVS:-1024,4096,16384}" --repeats 2 \
    --out "$OUT/rl_${tag}_throughput.json"
  stamp "$OUT/rl_${tag}_throughput.json"
fi
if has rl; then  # cpgjax rl's defaults on MuJoCo Warp, bounded by its training time
  rm -rf /tmp/rl_gallop
  t0=$(date +%s)
  step rl_gallop "${T_RL:-300}" "$PY" -m cpgjax rl gallop --backend mjx --mjx-impl warp \
    --envs "${RL_TRAIN_ENVS:-4096}" --steps "${RL_STEPS:-400000000}" --seeds 1 --no-video \
    --time-limit "${RL_TRAIN_S:-120}" --json --out /tmp/rl_gallop
  cp /tmp/rl_gallop/results.json "$OUT/rl_${tag}_gallop.json" 2>/dev/null \
    && stamp "$OUT/rl_${tag}_gallop.json" "command_wall_s=$(($(date +%s) - t0))"
fi
if has rl5; then  # five seeds as one jit(vmap) batch, compilation included in the wall time
  rm -rf /tmp/rl_seeds5
  t0=$(date +%s)
  step rl_seeds5 "${T_RL5:-330}" "$PY" -m cpgjax rl gallop --backend mjx --mjx-impl warp \
    --envs "${RL_TRAIN_ENVS:-4096}" --steps "${RL_STEPS:-400000000}" --seeds 5 --no-video \
    --time-limit "${RL5_TRAIN_S:-170}" --json --out /tmp/rl_seeds5
  cp /tmp/rl_seeds5/results.json "$OUT/rl_${tag}_seeds5.json" 2>/dev/null \
    && stamp "$OUT/rl_${tag}_seeds5.json" "command_wall_s=$(($(date +%s) - t0))"
fi
if has rlcomp; then  # the closed-loop comparison of issue 37 (docs/results/rl/README.md)
  rm -rf /tmp/rlcomp && mkdir -p /tmp/rlcomp/arms
  if [[ ${RLCOMP_REUSE:-1} == 1 ]]; then  # the episodic runs of docs/results/rl/arms/
    for arm in gallop-power gallop-openes crawl-power; do
      [[ -f docs/results/rl/arms/$arm/results.json ]] && cp -r "docs/results/rl/arms/$arm" /tmp/rlcomp/arms/
    done
  fi
  t0=$(date +%s)
  # shellcheck disable=SC2086
  step rlcomp "${T_RLCOMP:-540}" "$PY" experiments/rl_comparison.py --out /tmp/rlcomp \
    --backend mjx --mjx-impl warp --envs "${RLCOMP_ENVS:-128}" \
    --time-limit "${RLCOMP_TRAIN_S:-60}" --nthread "$(nproc)" --label "full, one GPU" ${RLCOMP_ARGS:-}
  cp /tmp/rlcomp/comparison.json "$OUT/rlcomp_${tag}.json" 2>/dev/null \
    && stamp "$OUT/rlcomp_${tag}.json" "command_wall_s=$(($(date +%s) - t0))"
  cp "$OUT/rlcomp.log" /tmp/rlcomp/ 2>/dev/null
  tar -czf "$OUT/rlcomp_${tag}.tar.gz" --exclude=tb -C /tmp rlcomp
fi
cat "$LOG"
exit 0
