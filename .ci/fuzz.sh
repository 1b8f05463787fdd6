#!/usr/bin/env bash
# cargo-fuzz over every decoder of outside bytes (fuzz/fuzz_targets/), each for a bounded
# time, from a seed corpus of the committed fixtures. Usage:
#   .ci/fuzz.sh            build, seed and run every target for FUZZ_SECONDS (default 20)
#   .ci/fuzz.sh seeds      only write the seed corpora (fuzz/corpus/<target>/)
#   FUZZ_SECONDS=600 .ci/fuzz.sh   a longer run by hand
#   FUZZ_DEV=1 .ci/fuzz.sh         unoptimised build (what CI runs: it builds in about
#                                  half the time; inputs run slower)
# Prints the executions per target (libFuzzer's "Done N runs") and fails on a finding
# (its reproducer stays in fuzz/artifacts/<target>/). Needs a nightly toolchain (the one
# pinned for Miri) and cargo-fuzz, which it installs if missing.
set -euo pipefail
cd "$(dirname "$0")/.."

FUZZ_TOOLCHAIN=${FUZZ_TOOLCHAIN:-nightly-2026-05-20}
FUZZ_SECONDS=${FUZZ_SECONDS:-20}
CARGO_FUZZ_VERSION=0.13.2
TARGETS=(piper_feedback go2_cdr ppcot_answer scenario_toml mission_config_toml act_config_json dataset_files)

seed() {
  local target=$1 dir=fuzz/corpus/$1
  mkdir -p "$dir"
  case $target in
    scenario_toml)
      cp tonav-sim/scenarios/*.toml "$dir/" ;;
    mission_config_toml)
      cp tests/data/*.toml "$dir/" ;;
    act_config_json)
      for f in tonav-policy/tests/act_fixture*/config.json; do
        cp "$f" "$dir/$(basename "$(dirname "$f")").json"
      done ;;
    ppcot_answer)
      printf '%s' '{"target": {"name": "drawer", "x": 0.5, "y": 0.6}, "landmarks": ["sofa"], "free_space": "ahead", "steps": [{"forward": 1.5}, {"turn_at": "sofa"}, {"approach": "drawer"}]}' >"$dir/plan.json" ;;
    dataset_files)
      # One seed per file: its selector byte, then the fixture's own bytes.
      local i=0
      for f in meta/info.json meta/stats.json meta/tasks.parquet \
        meta/episodes/chunk-000/file-000.parquet data/chunk-000/file-000.parquet; do
        { printf "\\x$(printf %02x "$i")"; cat "tonav-dataset/tests/dataset_fixture_lerobot/$f"; } >"$dir/file-$i"
        i=$((i + 1))
      done ;;
    piper_feedback | go2_cdr)
      : ;; # libFuzzer starts from nothing; both decoders are small.
  esac
}

for t in "${TARGETS[@]}"; do seed "$t"; done
[ "${1:-}" = seeds ] && exit 0

rustup toolchain install "$FUZZ_TOOLCHAIN" --profile minimal >/dev/null
if ! cargo fuzz --version 2>/dev/null | grep -q "$CARGO_FUZZ_VERSION"; then
  cargo install cargo-fuzz --version "$CARGO_FUZZ_VERSION" --locked
fi

profile=()
[ "${FUZZ_DEV:-0}" = 1 ] && profile=(--dev)
cd fuzz
cargo +"$FUZZ_TOOLCHAIN" fuzz build "${profile[@]}"
summary=()
for t in "${TARGETS[@]}"; do
  log=$(mktemp)
  if ! cargo +"$FUZZ_TOOLCHAIN" fuzz run "${profile[@]}" "$t" "corpus/$t" -- \
    -max_total_time="$FUZZ_SECONDS" -rss_limit_mb=2048 -print_final_stats=1 >"$log" 2>&1; then
    tail -n 40 "$log"
    echo "!! fuzz target $t found a failure (reproducer in fuzz/artifacts/$t/)" >&2
    exit 1
  fi
  runs=$(sed -n 's/^Done \([0-9]*\) runs.*/\1/p' "$log" | tail -n 1)
  summary+=("$t: ${runs:-?} executions in ${FUZZ_SECONDS} s")
  rm -f "$log"
done
printf '%s\n' "${summary[@]}"
