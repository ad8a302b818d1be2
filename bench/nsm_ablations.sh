#!/usr/bin/env bash
# The NSM ablation cells of docs/RESULTS.md, run one after another on the test seeds, each
# resumable: rerunning this script carries on where it stopped (`--resume`), and a cell that is
# complete runs nothing. Each cell is the shipped agent with one configuration, told apart by
# `--label`; `hanoi-bench report docs/results` makes the ablation table from them.
#
#   bash bench/nsm_ablations.sh [EPISODES]      # default 20 episodes per cell
#
# A file named STOP in docs/results stops the queue after the cell that is running.
set -euo pipefail
EPISODES=${1:-20}
OUT=${OUT:-docs/results}
export MUJOCO_GL=${MUJOCO_GL:-egl} PYOPENGL_PLATFORM=${PYOPENGL_PLATFORM:-egl}
# label  agent options (each switch off alone; nsm50 = the paper's 50-demonstration budget)
CELLS=(
  "paper preset=paper"
  "no-stall handover.stall=false"
  "nsm50 model=models/nsm-50"
  "no-back-off recovery.back_off=false"
  "no-grasp-search grasp_search.enabled=false"
  "no-reperceive recovery.reperceive_tries=0"
  "no-replace-stray recovery.replace_stray=false"
)
for cell in "${CELLS[@]}"; do
  read -r label opts <<<"$cell"
  for setting in hanoi3 hanoi4; do
    [[ -e "$OUT/STOP" ]] && { echo "STOP found in $OUT: stopping"; exit 0; }
    args=()
    for o in $opts; do args+=(--agent-opt "$o"); done
    echo "== $label $setting ($opts) $(date -u +%FT%TZ)"
    hanoi-bench run --agent nsm "${args[@]}" --label "$label" --setting "$setting" \
      --episodes "$EPISODES" --seed-set test --protocol paper --workers 2 --resume --no-bars \
      --out "$OUT"
  done
done
