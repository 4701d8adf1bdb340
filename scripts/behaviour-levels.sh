#!/usr/bin/env bash
# Train the SAC runs that give tasks their shipped behaviour levels, a queue of tasks over a few niced
# workers. Each task is `paws behaviour train --task T --ship` in its own run folder under SAC_DIR, so a
# run cut off (a stopped machine, a killed worker) resumes from its saved state when this script is
# started again; a task whose levels are shipped is skipped. Progress: SAC_DIR/<task>.log, and
# `paws behaviour status SAC_DIR/*-s0` (each run's step, pace, best checkpoint and levels so far).
#
#   SAC_DIR=../sac-runs WORKERS=2 scripts/behaviour-levels.sh [TASK ...]
#
# Run it from a checkout that other work does not disturb (a `git worktree`): it ships into that
# checkout's trainer/behaviour/checkpoints/<task>/.
set -euo pipefail
cd "$(dirname "$0")/.."
SAC_DIR=$(mkdir -p "${SAC_DIR:-../sac-runs}" && cd "${SAC_DIR:-../sac-runs}" && pwd)
WORKERS=${WORKERS:-2}
METAWORLD_STEPS=${METAWORLD_STEPS:-400000}
LOCOMOTION_STEPS=${LOCOMOTION_STEPS:-500000}
PAWS=${PAWS:-.venv/bin/paws}
if [ $# -gt 0 ]; then TASKS=("$@"); else
  TASKS=(button-press-v3 window-close-v3 faucet-close-v3 plate-slide-v3 Hopper-v5 push-back-v3 lever-pull-v3
         peg-insert-side-v3 Walker2d-v5 HalfCheetah-v5)
fi

exec 9>"$SAC_DIR/.runner.lock"
flock -n 9 || { echo "error: another runner holds $SAC_DIR/.runner.lock" >&2; exit 2; }
rm -rf "$SAC_DIR/claims" && mkdir -p "$SAC_DIR/claims"

worker() {
  for task in "${TASKS[@]}"; do
    [ -e "$SAC_DIR/$task.shipped" ] && continue
    mkdir "$SAC_DIR/claims/$task" 2>/dev/null || continue
    case "$task" in *-v3) steps=$METAWORLD_STEPS ;; *) steps=$LOCOMOTION_STEPS ;; esac
    echo "$(date -u +%FT%TZ) start $task (worker $1)" >> "$SAC_DIR/$task.log"
    if nice -n 10 "$PAWS" behaviour train --task "$task" --steps "$steps" --out "$SAC_DIR/$task-s0" --ship --nearest-at-budget \
        >> "$SAC_DIR/$task.log" 2>&1 && grep -q "^shipped to" "$SAC_DIR/$task.log"; then
      date -u +%FT%TZ > "$SAC_DIR/$task.shipped"
    fi
    echo "$(date -u +%FT%TZ) end $task" >> "$SAC_DIR/$task.log"
  done
}

for w in $(seq 1 "$WORKERS"); do worker "$w" & done
wait
