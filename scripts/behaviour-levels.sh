#!/usr/bin/env bash
# Train the SAC runs that give tasks their shipped behaviour levels, a queue of tasks over a few niced
# workers. Each task is `paws behaviour train --task T --ship` in its own run folder under SAC_DIR, so a
# run cut off (a stopped machine, a killed worker) resumes from its saved state when this script is
# started again; a task whose levels are shipped is skipped. Progress: SAC_DIR/<task>.log, and
# `paws behaviour status SAC_DIR/*-s0` (each run's step, pace, best checkpoint and levels so far).
#
#   SAC_DIR=../sac-runs WORKERS=2 scripts/behaviour-levels.sh [TASK[:STEPS] ...]
#
# TASK:STEPS gives that task a budget of its own (default METAWORLD_STEPS, LOCOMOTION_STEPS). A
# shipped task is skipped unless its budget is larger than the one it shipped at: then its run
# resumes and trains on (a locomotion run until its best return reaches the paper's best method's,
# `--return-target`), and its levels are selected and shipped again.
#
# Run it from a checkout that other work does not disturb (a `git worktree`): it ships into that
# checkout's trainer/behaviour/checkpoints/<task>/. A run that must outlast its machine is carried by a
# snapshot (`paws behaviour snapshot SAC_DIR/<task>-s0 --to experiments/sac/<task>-s0`, committed):
# where SAC_DIR has no saved state for a task, the queue starts from its snapshot in SNAPSHOT_DIR
# (default the checkout's experiments/sac).
set -euo pipefail
cd "$(dirname "$0")/.."
SAC_DIR=$(mkdir -p "${SAC_DIR:-../sac-runs}" && cd "${SAC_DIR:-../sac-runs}" && pwd)
WORKERS=${WORKERS:-2}
METAWORLD_STEPS=${METAWORLD_STEPS:-400000}
LOCOMOTION_STEPS=${LOCOMOTION_STEPS:-500000}
PASSED_AFTER=${PASSED_AFTER:-50000}  # a band every checkpoint of the last 50k steps is above is passed
PAWS=${PAWS:-.venv/bin/paws}
SNAPSHOT_DIR=${SNAPSHOT_DIR:-experiments/sac}
if [ $# -gt 0 ]; then TASKS=("$@"); else
  TASKS=(button-press-v3 window-close-v3 faucet-close-v3 plate-slide-v3 Hopper-v5 push-back-v3 lever-pull-v3
         peg-insert-side-v3 Walker2d-v5 HalfCheetah-v5)
fi

exec 9>"$SAC_DIR/.runner.lock"
flock -n 9 || { echo "error: another runner holds $SAC_DIR/.runner.lock" >&2; exit 2; }
rm -rf "$SAC_DIR/claims" && mkdir -p "$SAC_DIR/claims"

worker() {
  for spec in "${TASKS[@]}"; do
    task=${spec%%:*}
    case "$task" in *-v3) steps=$METAWORLD_STEPS ;; *) steps=$LOCOMOTION_STEPS ;; esac
    [ "$spec" != "$task" ] && steps=${spec#*:}
    marker="$SAC_DIR/$task.shipped"  # the date it shipped and the budget it ran under
    if [ -e "$marker" ]; then
      shipped_at=$(awk '{print $2}' "$marker")
      [ "$spec" = "$task" ] || [ "${shipped_at:-0}" -ge "$steps" ] && continue
    fi
    mkdir "$SAC_DIR/claims/$task" 2>/dev/null || continue
    echo "$(date -u +%FT%TZ) start $task, budget $steps steps (worker $1)" >> "$SAC_DIR/$task.log"
    snap="$SNAPSHOT_DIR/$task-s0"
    if [ ! -e "$SAC_DIR/$task-s0/state/progress.json" ] && [ -e "$snap/state/progress.json" ]; then
      rm -rf "$SAC_DIR/$task-s0" && cp -r "$snap" "$SAC_DIR/$task-s0"
      echo "$(date -u +%FT%TZ) $task starts from the snapshot $snap" >> "$SAC_DIR/$task.log"
    fi
    lines=$(wc -l < "$SAC_DIR/$task.log")
    if nice -n 10 "$PAWS" behaviour train --task "$task" --steps "$steps" --out "$SAC_DIR/$task-s0" \
        --passed-after "$PASSED_AFTER" --ship --nearest-at-budget \
        >> "$SAC_DIR/$task.log" 2>&1 && tail -n +"$lines" "$SAC_DIR/$task.log" | grep -q "^shipped to"; then
      echo "$(date -u +%FT%TZ) $steps" > "$marker"
    fi
    echo "$(date -u +%FT%TZ) end $task" >> "$SAC_DIR/$task.log"
  done
}

for w in $(seq 1 "$WORKERS"); do worker "$w" & done
wait
