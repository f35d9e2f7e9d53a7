# Sourced by the GPU scripts: `step NAME SECONDS CMD...` runs CMD cut at SECONDS, its output
# in $OUT/NAME.log, and appends "NAME: exit RC after S s" to $LOG (a failing step does not
# stop the script).
step() {
  local name=$1 limit=$2; shift 2
  local t0
  t0=$(date +%s)
  timeout --signal=INT --kill-after=15 "$limit" "$@" > "$OUT/$name.log" 2>&1
  echo "$name: exit $? after $(($(date +%s) - t0)) s" | tee -a "$LOG"
}
