#!/usr/bin/env bash
# Measures where the mission's approach really ends, per task, over seeds: the final
# base pose against the manipulation-ready pose (`final_pose_error` of `tonav sim
# --json`: stand-off, lateral and yaw error; signs as in the mission report). Writes
# one CSV row per (task, seed) and a summary (mean and standard deviation per task) to
# scripts/approach_end_distribution.csv and scripts/approach_end_summary.csv. The
# randomisation of `tonav teleop --randomize` (tonav_sim::expert::RandomizationRanges::
# for_task) takes its base-pose ranges from the summary.
#
# Usage: scripts/approach_end_distribution.sh [SEEDS]   (default 20; seeds 0 .. SEEDS-1)
# Needs the example binary: cargo build --profile test --all-features --example tonav
set -euo pipefail
cd "$(dirname "$0")/.."
seeds=${1:-20}
bin=${TONAV_BIN:-${CARGO_TARGET_DIR:-target}/debug/examples/tonav}
out=scripts/approach_end_distribution.csv
summary=scripts/approach_end_summary.csv
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
echo "task,seed,success,stand_off_error_m,lateral_error_m,yaw_error_rad" > "$out"
for task in drawer lamp toilet-lid; do
  for ((s = 0; s < seeds; s++)); do
    "$bin" sim --task "$task" --seed "$s" --json "$tmp/r.json" > /dev/null 2>&1 || true
    python3 - "$task" "$s" "$tmp/r.json" >> "$out" <<'PY'
import json, sys
task, seed, path = sys.argv[1:4]
try:
    r = json.load(open(path))
except Exception:
    print(f"{task},{seed},,,,"); sys.exit()
reps = r if isinstance(r, list) else r.get("runs", [r])
for rep in reps:
    e = rep.get("final_pose_error") or {}
    print(f"{task},{seed},{str(rep.get('success')).lower()},{e.get('stand_off_error_m','')},"
          f"{e.get('lateral_error_m','')},{e.get('yaw_error_rad','')}")
PY
    rm -f "$tmp/r.json"
  done
done
python3 - "$out" > "$summary" <<'PY'
import csv, statistics, sys
rows = list(csv.DictReader(open(sys.argv[1])))
print("task,n,stand_off_mean_m,stand_off_std_m,lateral_mean_m,lateral_std_m,yaw_mean_rad,yaw_std_rad")
for task in ["drawer", "lamp", "toilet-lid"]:
    rs = [r for r in rows if r["task"] == task and r["lateral_error_m"] not in ("", "None")]
    cols = []
    for k in ["stand_off_error_m", "lateral_error_m", "yaw_error_rad"]:
        v = [float(r[k]) for r in rs]
        cols += [statistics.fmean(v) if v else float("nan"), statistics.stdev(v) if len(v) > 1 else float("nan")]
    print(task + "," + str(len(rs)) + "," + ",".join(f"{c:.5f}" for c in cols))
PY
cat "$summary"
