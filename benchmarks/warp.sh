#!/usr/bin/env bash
# MuJoCo Warp beside MJX-JAX on a GPU machine (benchmarks/warp_probe.py), from the repository
# root. warp-lang's wheel (150 MB) is larger than one transfer can hold, so it arrives in
# parts under $PARTS (default /tmp/wparts):
#   warp_py.tar.xz                      warp-lang 1.20.1 without bin/, examples and tests
#   warpso.xz.part00 .. part04          warp/bin/warp.so, xz-compressed and split (`split -b`)
# Made from the wheel with:
#   unzip warp_lang-1.20.1-*.whl -d w && xz -9 -T0 -c w/warp/bin/warp.so | split -b 20000000 -d - warpso.xz.part
#   tar -cJf warp_py.tar.xz -C w --exclude warp/bin --exclude warp/examples --exclude warp/tests warp warp_lang-1.20.1.dist-info
# (warp-clang.so, Warp's CPU compiler, is not needed on a GPU.) Knobs: OUT, PYTHON, PARTS,
# SITE (default /tmp/site), INSTALL=0 (keep the installed mujoco), T_PROBE (default 300 s),
# PROBE_ARGS (extra warp_probe.py arguments), T_BENCH (default 200 s).
set -u
PY=${PYTHON:-python3}
OUT=${OUT:-./gpu_out}
PARTS=${PARTS:-/tmp/wparts}
SITE=${SITE:-/tmp/site}
mkdir -p "$OUT" "$SITE"
if [[ ${INSTALL:-1} == 1 ]] && ls .whl/*.whl >/dev/null 2>&1 && [[ ! -d $SITE/mujoco ]]; then
  "$PY" -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --upgrade \
    --target "$SITE" .whl/*.whl || exit 1
fi
if [[ ! -f $SITE/warp/bin/warp.so ]]; then
  tar -xJf "$PARTS/warp_py.tar.xz" -C "$SITE" || exit 1
  mkdir -p "$SITE/warp/bin"
  cat "$PARTS"/warpso.xz.part0* | xz -d -T0 > "$SITE/warp/bin/warp.so" || exit 1
fi
export PYTHONPATH=$SITE:$PWD MUJOCO_GL=disabled PYTHONUNBUFFERED=1 WARP_CACHE_PATH=/tmp/warp_cache
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv > "$OUT/warp_gpu.txt" 2>&1
nproc >> "$OUT/warp_gpu.txt"
LOG=$OUT/warp_gpu.txt
# shellcheck source=benchmarks/step.sh
source benchmarks/step.sh
# shellcheck disable=SC2086
step warp_probe "${T_PROBE:-300}" "$PY" benchmarks/warp_probe.py --out "$OUT/warp.json" ${PROBE_ARGS:-}
# the engine itself on MuJoCo Warp (buffers sized per batch), beside raw MJX on the same impl
step bench_warp "${T_BENCH:-200}" "$PY" -m cpgjax bench --backend mjx --impl warp \
  --robot ghostdog --robot nao --batch 10 400 4096 16384 --seconds 1 --repeats 2 --json \
  --partial "$OUT/bench_warp.json"
tail -n 3 "$OUT/warp_probe.log" "$OUT/bench_warp.log"
exit 0
