#!/usr/bin/env bash
# Issue 16's Table II in simulation, from scratch: record -> train -> evaluate.
#
#   bash scripts/table2.sh [OUT]        (from the repository root; OUT default outputs/table2)
#
# Per task, randomised scripted-expert demonstrations are recorded in both modes
# (velocity-coupled and --position-only), four policies are trained with the stock
# `lerobot-train` (ACT, LeRobot's own; act_velocity, this repository's plugin; each on
# each mode) and each is evaluated with `tonav eval` over SEEDS seeds from the
# randomised ready-pose distribution. Every step is seeded: recordings use episode
# seeds 0..EPISODES-1, training --seed=1000, evaluation seeds from 1000000.
#
# Settings (environment):
#   OBSERVATION  what the policies see of the scene: "thumbnail" (default; the camera's
#             16x12 RGB-D thumbnail as observation.environment_state, recorded with
#             `tonav teleop --thumbnail`, trained on a copy of the dataset without images,
#             with TONAV_CACHE_FRAMES=1: no image backbone, ~0.03 s a training step on a
#             2-core CPU) or "image" (the 160x120 image through ACT's ResNet-18, ~0.4 s a
#             step there: for a GPU, DEVICE=cuda)
#   TASKS     tasks to run (default "drawer lamp toilet-lid")
#   VARIANTS  any of act_velocity:coupled act:coupled act_velocity:position_only
#             act:position_only (default: all four)
#   EPISODES  demonstrations per task and mode (default 40)
#   STEPS     training steps per policy (default 2000)
#   BATCH     batch size (default: thumbnail 32, image 8)
#   LR        learning rate, transformer and backbone (default: thumbnail 3e-4, image 1e-4)
#   DIM       transformer width (default: thumbnail 128, image 64; feed-forward 4 x DIM)
#   SEEDS     evaluation seeds per policy (default 20)
#   LATENCY_MS  the inference latency charged per chunk in simulated time (default 40)
#   DEVICE    cpu or cuda (default cpu)
#   TRAIN_ARGS  extra lerobot-train arguments, split on spaces (default none)
#   TONAV_VENV  the Python 3.12 venv with lerobot 0.6.1 and the plugin (default
#             python/.venv, as python/test.sh makes it)
#   TONAV_BIN the tonav binary, built with --features act (default: built here, release)
#
# Model (all four policies): dim_model DIM, 4 heads, feed-forward 4 x DIM, 4 encoder
# and 4 decoder layers, no dropout, chunk 30, no CVAE (--policy.use_vae=false: the scripted
# expert is deterministic, and with the CVAE the eval-mode chunk ignored the state, see
# the README); with images a ResNet-18 backbone from random weights on the dataset's
# 160x120 images. Outputs: OUT/<task>/demos-<mode>/ (datasets),
# OUT/<task>/<policy>-<mode>/ (training runs), OUT/<task>/<policy>-<mode>.eval.json,
# OUT/<task>/trace-<policy>-<mode>/ (joint traces), OUT/table2.csv (one row per task,
# policy and mode), OUT/table2.md (Table II's shape, scripts/table2_summary.py) and
# OUT/fig8_drawer_joints.png. Existing datasets and finished
# training runs are reused, so an interrupted run resumes where it stopped; a run over
# some TASKS or VARIANTS keeps the CSV rows of the other cells already in OUT.
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
OUT="${1:-outputs/table2}"
OBSERVATION="${OBSERVATION:-thumbnail}"
case "$OBSERVATION" in
    thumbnail) defaults=(2000 32 3e-4 128) ;;
    image) defaults=(2000 8 1e-4 64) ;;
    *) echo "table2.sh: OBSERVATION is thumbnail or image, not '$OBSERVATION'" >&2; exit 1 ;;
esac
TASKS="${TASKS:-drawer lamp toilet-lid}"
VARIANTS="${VARIANTS:-act_velocity:coupled act:coupled act_velocity:position_only act:position_only}"
EPISODES="${EPISODES:-40}"
STEPS="${STEPS:-${defaults[0]}}"
BATCH="${BATCH:-${defaults[1]}}"
LR="${LR:-${defaults[2]}}"
DIM="${DIM:-${defaults[3]}}"
SEEDS="${SEEDS:-20}"
LATENCY_MS="${LATENCY_MS:-40}"
DEVICE="${DEVICE:-cpu}"
read -r -a train_args <<<"${TRAIN_ARGS:-}"
VENV="${TONAV_VENV:-python/.venv}"
if [ -z "${TONAV_BIN:-}" ]; then
    cargo build --release --features act --example tonav
    TONAV_BIN=target/release/examples/tonav
fi
[ -x "$VENV/bin/lerobot-train" ] || {
    echo "table2.sh: $VENV/bin/lerobot-train not found: run 'bash python/test.sh' once (it makes the venv) or set TONAV_VENV" >&2
    exit 1
}
export HF_HUB_OFFLINE=1 HF_DATASETS_OFFLINE=1 TOKENIZERS_PARALLELISM=false
record_args=()
obs_args=()
if [ "$OBSERVATION" = thumbnail ]; then
    record_args=(--thumbnail)
    obs_args=('--policy.normalization_mapping={"VISUAL": "IDENTITY", "STATE": "MEAN_STD", "ENV": "MEAN_STD", "ACTION": "MEAN_STD"}')
    # The camera-free training copies keep their frames in memory (see the plugin's patches).
    export TONAV_CACHE_FRAMES=1
fi
mkdir -p "$OUT"
CSV="$OUT/table2.csv"
header="task,policy,demonstrations,episodes,steps,seeds,success,successes,contact_losses,mean_rms_jerk_rad_s3,mean_tracking_rms_rad,chunks_rejected,chunks_submitted,train_s,eval_s,observation"
# A run over some tasks or variants keeps the other rows of an earlier run into the same
# OUT: only the cells it runs are written anew.
cells=()
for task in $TASKS; do
    for variant in $VARIANTS; do
        cells+=("^$task,${variant%%:*},${variant##*:},")
    done
done
kept=""
if [ -f "$CSV" ]; then
    kept="$(tail -n +2 "$CSV" | grep -v -E "$(IFS='|'; echo "${cells[*]}")")" || true
fi
{
    echo "$header"
    [ -z "$kept" ] || echo "$kept"
} >"$CSV"

for task in $TASKS; do
    for mode in coupled position_only; do
        case " $VARIANTS " in *":$mode "*) ;; *) continue ;; esac
        demos="$OUT/$task/demos-$mode"
        have=0
        if [ -f "$demos/$task/meta/info.json" ]; then
            have="$("$VENV/bin/python" -c 'import json,sys; print(json.load(open(sys.argv[1]))["total_episodes"])' "$demos/$task/meta/info.json")"
        fi
        if [ "$have" -lt "$EPISODES" ]; then
            echo "== $task: recording $((EPISODES - have)) $mode demonstrations into $demos"
            flag=()
            [ "$mode" = position_only ] && flag=(--position-only)
            "$TONAV_BIN" teleop --master sim --follower sim --task "$task" --randomize \
                --record "$demos" --episodes "$((EPISODES - have))" ${flag[@]+"${flag[@]}"} \
                ${record_args[@]+"${record_args[@]}"} | tail -n 3
            rm -rf "$demos/$task-without-images"
        fi
        if [ "$OBSERVATION" = thumbnail ] && [ ! -f "$demos/$task-without-images/meta/info.json" ]; then
            rm -rf "$demos/$task-without-images"
            "$VENV/bin/python" python/lerobot_policy_act_velocity/scripts/without_images.py \
                "$demos/$task" "$demos/$task-without-images" 2>/dev/null
        fi
    done
    for variant in $VARIANTS; do
        policy="${variant%%:*}"
        mode="${variant##*:}"
        run="$OUT/$task/$policy-$mode"
        train_root="$OUT/$task/demos-$mode/$task"
        [ "$OBSERVATION" = thumbnail ] && train_root="$train_root-without-images"
        ckpt="$run/checkpoints/last/pretrained_model"
        train_s=0
        if [ ! -f "$ckpt/model.safetensors" ]; then
            rm -rf "$run"
            echo "== $task: training $policy on $mode demonstrations ($STEPS steps)"
            start=$(date +%s)
            type_args=(--policy.type="$policy")
            [ "$policy" = act ] && type_args+=(--policy.pretrained_backbone_weights=null --policy.chunk_size=30 --policy.n_action_steps=30)
            "$VENV/bin/lerobot-train" "${type_args[@]}" \
                --dataset.repo_id="local/$task-$mode" --dataset.root="$train_root" \
                --policy.device="$DEVICE" --policy.push_to_hub=false --wandb.enable=false \
                --policy.dim_model="$DIM" --policy.n_heads=4 --policy.dim_feedforward="$((4 * DIM))" \
                --policy.n_encoder_layers=4 --policy.n_decoder_layers=4 --policy.dropout=0.0 \
                --policy.use_vae=false \
                ${obs_args[@]+"${obs_args[@]}"} \
                --policy.optimizer_lr="$LR" --policy.optimizer_lr_backbone="$LR" \
                --batch_size="$BATCH" --steps="$STEPS" --save_freq="$STEPS" --log_freq=100 \
                --num_workers=0 --seed=1000 --output_dir="$run" ${train_args[@]+"${train_args[@]}"} 2>&1 | stdbuf -oL tr "\r" "\n" | grep --line-buffered -E "step:|Error|error" \
                | grep --line-buffered -v -E "torchcodec|libav|FFmpeg|load this library" || true
            [ -f "$ckpt/model.safetensors" ] || { echo "table2.sh: training $run failed" >&2; exit 1; }
            train_s=$(($(date +%s) - start))
            echo "$train_s" >"$run/train_seconds"
        else
            train_s="$(cat "$run/train_seconds" 2>/dev/null || echo 0)"
        fi
        echo "== $task: evaluating $policy ($mode) over $SEEDS seeds"
        start=$(date +%s)
        "$TONAV_BIN" eval --task "$task" --policy "$ckpt" --seeds "$SEEDS" \
            --policy-latency-ms "$LATENCY_MS" --quiet --json "$OUT/$task/$policy-$mode.eval.json" \
            --trace "$OUT/$task/trace-$policy-$mode" | tail -n 2
        eval_s=$(($(date +%s) - start))
        "$VENV/bin/python" - "$OUT/$task/$policy-$mode.eval.json" "$task" "$policy" "$mode" "$EPISODES" "$STEPS" "$train_s" "$eval_s" "$OBSERVATION" >>"$CSV" <<'PY'
import json, sys
path, task, policy, mode, episodes, steps, train_s, eval_s, observation = sys.argv[1:]
(r,) = json.load(open(path))
s = r["summary"]
print(f"{task},{policy},{mode},{episodes},{steps},{s['runs']},{s['success_rate']:.2f},{s['successes']},"
      f"{s['contact_losses']},{s['mean_rms_jerk_rad_s3']:.3f},{s['mean_tracking_rms_rad']:.4f},"
      f"{s['chunks_rejected']},{s['chunks_submitted']},{train_s},{eval_s},{observation}")
PY
    done
done
# Fig. 8: joints 1-3 of ACT vs the action-velocity policy (velocity-coupled
# demonstrations) on the drawer, on the first evaluation seed both did (else the first).
fig8_seed="$("$VENV/bin/python" - "$OUT/drawer" <<'PY' 2>/dev/null || echo 1000000
import json, sys
from pathlib import Path
d = Path(sys.argv[1])
(a,) = json.loads((d / "act-coupled.eval.json").read_text())
(b,) = json.loads((d / "act_velocity-coupled.eval.json").read_text())
done = {r["seed"] for r in b["rows"] if r["success"]}
both = [r["seed"] for r in a["rows"] if r["success"] and r["seed"] in done]
print(both[0] if both else a["rows"][0]["seed"])
PY
)"
fig8_act="$OUT/drawer/trace-act-coupled/drawer_seed$fig8_seed.csv"
fig8_av="$OUT/drawer/trace-act_velocity-coupled/drawer_seed$fig8_seed.csv"
if [ -f "$fig8_act" ] && [ -f "$fig8_av" ]; then
    "$TONAV_BIN" plot-joints --out "$OUT/fig8_drawer_joints.png" \
        --title "drawer, seed $fig8_seed: ACT vs action-velocity (coupled demonstrations)" \
        "ACT=$fig8_act" "action-velocity=$fig8_av"
fi
"$VENV/bin/python" scripts/table2_summary.py "$OUT" >"$OUT/table2.md"
echo "table2.sh: results in $CSV and, in Table II's shape, $OUT/table2.md"
cat "$OUT/table2.md"
