#!/usr/bin/env bash
# MuJoCo Warp beside MJX-JAX on a GPU machine (benchmarks/warp_probe.py), from the repository
# root. warp-lang's wheel (150 MB) is larger than one transfer can hold, so it arrives in
# parts under $PARTS (default /tmp/wparts):
#   warp_py.tar.xz                      warp-lang 1.20.1 without bin/, examples and tests
#   warpso.xz.part00 .. part04          warp/bin/warp.so, xz-compressed and split (`split -b`)
#   mujoco_warp-3.17.0-py3-none-any.whl
# Made from the wheel with:
#   unzip warp_lang-1.20.1-*.whl -d w && xz -9 -T0 -c w/warp/bin/warp.so | split -b 20000000 -d - warpso.xz.part
#   tar -cJf warp_py.tar.xz -C w --exclude warp/bin --exclude warp/examples --exclude warp/tests warp warp_lang-1.20.1.dist-info
# (warp-clang.so, Warp's CPU compiler, is not needed on a GPU.) Knobs: OUT, PYTHON, PARTS,
# SITE (default /tmp/site), INSTALL=0 (keep the installed mujoco), T_PROBE (default 420 s),
# PROBE_ARGS (extra warp_probe.py arguments).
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
  "$PY" -m zipfile -e "$PARTS"/mujoco_warp-3.17.0-py3-none-any.whl "$SITE" || exit 1
fi
export PYTHONPATH=$SITE:$PWD MUJOCO_GL=disabled PYTHONUNBUFFERED=1 WARP_CACHE_PATH=/tmp/warp_cache
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv > "$OUT/warp_gpu.txt" 2>&1
nproc >> "$OUT/warp_gpu.txt"
t0=$(date +%s)
# shellcheck disable=SC2086
timeout --signal=INT --kill-after=15 "${T_PROBE:-420}" "$PY" benchmarks/warp_probe.py \
  --out "$OUT/warp.json" ${PROBE_ARGS:-} > "$OUT/warp.log" 2>&1
echo "warp_probe: exit $? after $(($(date +%s) - t0)) s" | tee -a "$OUT/warp_gpu.txt"
tail -5 "$OUT/warp.log"
exit 0
