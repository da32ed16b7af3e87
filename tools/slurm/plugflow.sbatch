#!/usr/bin/env bash
#SBATCH --job-name=plugflow
#SBATCH --nodes=1
#SBATCH --ntasks=1
#SBATCH --cpus-per-task=16
#SBATCH --time=24:00:00
#SBATCH --requeue
#SBATCH --open-mode=append
#SBATCH --signal=B:TERM@300
#SBATCH --output=%x-%j.out
#
# plugflow Slurm job: starts a run, or resumes it from its newest checkpoint,
# and requeues itself until the scene's end is reached. See README.md here.
#
#   sbatch tools/slurm/plugflow.sbatch SCENE.toml DIR   # start, or resume DIR
#   sbatch tools/slurm/plugflow.sbatch DIR              # resume DIR
#   PLUGFLOW_SCENE=SCENE.toml PLUGFLOW_DIR=DIR sbatch tools/slurm/plugflow.sbatch
#
# Arguments win over the environment:
#   PLUGFLOW_SCENE         scene file, needed only for a fresh start
#   PLUGFLOW_DIR           output directory of the run
#   PLUGFLOW_BIN           plugflow executable (default: build/plugflow of the
#                          repository holding this script, else of
#                          $SLURM_SUBMIT_DIR; a bare name is looked up on PATH)
#   PLUGFLOW_MAX_RESTARTS  most requeues of one job (default 50)
#
# Threads: --threads $SLURM_CPUS_PER_TASK. Signals to the batch shell:
#   TERM  (Slurm, --signal=B:TERM@300, 5 min before the wall-time limit):
#         forwarded to plugflow, which checkpoints; the job requeues itself.
#   USR1  forwarded: plugflow checkpoints and carries on.
#   INT   plugflow checkpoints and stops; the job is NOT requeued.
# Send them with: scancel --batch --signal=USR1 JOBID
#
# Decisions when plugflow has ended (DIR/run_state, exit status):
#   finished                 -> exit 0, done
#   failed, or status 2 or 3 -> no requeue, exit with plugflow's status
#   interrupted              -> scontrol requeue $SLURM_JOB_ID, exit 0
#   anything else            -> requeue if DIR/checkpoints/ has a checkpoint
# No requeue after INT, when Slurm is already ending the job (scancel,
# time limit, preemption: its JobState is no longer RUNNING), or when the job
# has been requeued PLUGFLOW_MAX_RESTARTS times (SLURM_RESTART_COUNT, else
# the count in DIR/.slurm_restarts).

set -uo pipefail

me=plugflow.sbatch
say() { printf '[%s %s] %s\n' "$me" "$(date '+%F %T')" "$*"; }
die() { say "error: $2"; exit "$1"; }

# ---------------------------------------------------------------- arguments
case "${1:-}" in
  -h|--help) sed -n '12,42p' "${BASH_SOURCE[0]}" | sed 's/^# \{0,1\}//'; exit 0 ;;
esac
scene=${PLUGFLOW_SCENE:-}
dir=${PLUGFLOW_DIR:-}
case $# in
  0) ;;
  1) dir=$1 ;;
  2) scene=$1; dir=$2 ;;
  *) die 2 "too many arguments ($#); usage: sbatch tools/slurm/$me [SCENE.toml] DIR" ;;
esac
[[ -n $dir ]] || die 2 "no run directory: give SCENE DIR as arguments or set PLUGFLOW_DIR"
dir=${dir%/}

max_restarts=${PLUGFLOW_MAX_RESTARTS:-50}
[[ $max_restarts =~ ^[0-9]+$ ]] ||
  die 2 "PLUGFLOW_MAX_RESTARTS must be a non-negative integer, not '$max_restarts'"

# ---------------------------------------------------------------- executable
# Under Slurm this script runs from a copy in the spool directory, so the
# repository is found from the script's own location only when it is run in
# place; otherwise from the directory sbatch was called in.
script_dir=$(cd "$(dirname "${BASH_SOURCE[0]}")" 2>/dev/null && pwd) || script_dir=
if [[ -n ${PLUGFLOW_BIN:-} ]]; then
  bin=$PLUGFLOW_BIN
  if [[ $bin != */* ]]; then
    bin=$(command -v "$bin") || die 1 "PLUGFLOW_BIN='$PLUGFLOW_BIN' is not on PATH"
  fi
  [[ -x $bin && ! -d $bin ]] || die 1 "PLUGFLOW_BIN='$bin' is not an executable file"
else
  bin=
  for c in ${script_dir:+"$script_dir/../../build/plugflow"} \
           ${SLURM_SUBMIT_DIR:+"$SLURM_SUBMIT_DIR/build/plugflow"}; do
    if [[ -x $c && ! -d $c ]]; then bin=$c; break; fi
  done
  [[ -n $bin ]] || die 1 "no plugflow executable at ${script_dir:-?}/../../build/plugflow or ${SLURM_SUBMIT_DIR:-\$SLURM_SUBMIT_DIR}/build/plugflow: build it (tools/build) or set PLUGFLOW_BIN"
fi

# ---------------------------------------------------------------- helpers
has_checkpoint() {
  [[ -d $dir/checkpoints ]] && [[ -n $(ls -A "$dir/checkpoints" 2>/dev/null) ]]
}
read_run_state() {
  local s=
  [[ -f $dir/run_state ]] && read -r s <"$dir/run_state"
  s=${s//[[:space:]]/}
  printf '%s' "${s:-none}"
}
restart_file=$dir/.slurm_restarts
job=${SLURM_JOB_ID:-}
# Times this job has been requeued: Slurm's count when it gives one, else our
# own, kept per job id in DIR/.slurm_restarts (a new submission starts at 0).
restart_count() {
  if [[ -n ${SLURM_RESTART_COUNT:-} ]]; then
    printf '%s' "$SLURM_RESTART_COUNT"; return
  fi
  local k v fjob='' fn=0
  if [[ -f $restart_file ]]; then
    while IFS='=' read -r k v; do
      case $k in job_id) fjob=$v ;; restarts) fn=$v ;; esac
    done <"$restart_file"
  fi
  [[ $fn =~ ^[0-9]+$ ]] || fn=0
  if [[ -n $job && $fjob == "$job" ]]; then printf '%s' "$fn"; else printf 0; fi
}
resubmit_hint="to continue later: sbatch tools/slurm/$me $dir  (or: $bin resume $dir)"

# ---------------------------------------------------------------- start
restarts=$(restart_count)
threads=${SLURM_CPUS_PER_TASK:-}
say "job ${job:-<not under Slurm>} on $(hostname 2>/dev/null || echo '?'), restart $restarts of at most $max_restarts, threads ${threads:-default}"
say "plugflow: $bin; run directory: $dir"

if (( restarts > max_restarts )); then
  die 1 "restart limit exceeded ($restarts > PLUGFLOW_MAX_RESTARTS=$max_restarts): not starting; $resubmit_hint"
fi

state=$(read_run_state)
if [[ $state == finished ]]; then
  say "decision: $dir/run_state is 'finished': nothing to do, exit 0"
  exit 0
fi

args=()
[[ -n $threads ]] && args+=(--threads "$threads")
if has_checkpoint || [[ -f $dir/run_state ]]; then
  [[ -n $scene ]] && say "note: $dir already holds a run; resuming it and ignoring the scene $scene"
  cmd=("$bin" resume "$dir" "${args[@]}")
  say "decision: resume (run_state '$state', checkpoint: $(has_checkpoint && echo yes || echo no)): ${cmd[*]}"
else
  [[ -n $scene ]] || die 2 "$dir has no run to resume and no scene was given: sbatch tools/slurm/$me SCENE.toml $dir"
  [[ -f $scene ]] || die 2 "scene file '$scene' not found (relative paths are from $(pwd))"
  cmd=("$bin" run "$scene" -o "$dir" "${args[@]}")
  say "decision: fresh start: ${cmd[*]}"
fi
[[ -n $threads && -z ${OMP_NUM_THREADS:-} ]] && export OMP_NUM_THREADS=$threads

# ---------------------------------------------------------------- run
# plugflow runs in the background so that the shell can take Slurm's signals
# (bash runs a trap only between commands, never while a foreground child
# runs) and pass them on. Traps are set before the start; a signal that
# arrives before the PID is known is passed on right after.
child=
pending=
stop_for_good=0
term_sent=0
forward() {  # $1: signal the shell got, $2: signal to send on
  local got=$1 send=${2:-$1}
  [[ $got == INT ]] && stop_for_good=1
  if [[ -z $child ]]; then pending=$send; return; fi
  if ! kill -0 "$child" 2>/dev/null; then
    say "got SIG$got after plugflow ended: ignored"; return
  fi
  if [[ $send == TERM ]]; then
    if (( term_sent )); then say "got SIG$got again: plugflow (pid $child) is already stopping"; return; fi
    term_sent=1
  fi
  say "got SIG$got: sending SIG$send to plugflow (pid $child)$([[ $send == TERM ]] && echo ', waiting for its checkpoint')"
  kill -s "$send" "$child" 2>/dev/null || true
}
trap 'forward TERM' TERM
trap 'forward USR1' USR1
trap 'forward INT TERM' INT

"${cmd[@]}" &
child=$!
if [[ -n $pending ]]; then p=$pending; pending=; forward "$p"; fi

# wait returns early (status > 128) whenever a trapped signal arrives; wait
# again until plugflow itself has ended.
while :; do
  wait "$child"
  status=$?
  kill -0 "$child" 2>/dev/null || break
done
# If plugflow ended while the last wait was being interrupted, its status is
# still known to the shell: fetch it.
if (( status > 128 )); then
  wait "$child" 2>/dev/null; s=$?
  (( s != 127 )) && status=$s
fi

state=$(read_run_state)
say "plugflow ended: exit status $status, run_state '$state'"

# ---------------------------------------------------------------- decide
requeue() {  # $1: why
  if [[ -z $job ]]; then
    say "decision: $1, but this is not a Slurm job: not requeueing; $resubmit_hint"
    exit 0
  fi
  if (( stop_for_good )); then
    say "decision: $1, but SIGINT asked to stop: not requeueing; run_state stays '$state'; $resubmit_hint"
    exit 0
  fi
  if (( restarts >= max_restarts )); then
    say "decision: $1, but the restart limit is reached ($restarts of PLUGFLOW_MAX_RESTARTS=$max_restarts): not requeueing; $resubmit_hint"
    exit 0
  fi
  local info jstate=
  if info=$(scontrol show job -o "$job" 2>/dev/null); then
    [[ $info =~ (^|[[:space:]])JobState=([A-Z_]+) ]] && jstate=${BASH_REMATCH[2]}
  fi
  case $jstate in
    COMPLETING|CANCELLED|TIMEOUT|PREEMPTED|REQUEUED|REQUEUE_HOLD|REQUEUE_FED|DEADLINE|NODE_FAIL|COMPLETED|FAILED|OUT_OF_MEMORY|BOOT_FAIL)
      say "decision: $1, but Slurm is already ending this job (JobState=$jstate: scancel, time limit or preemption): not requeueing here (a preempted --requeue job is requeued by Slurm); $resubmit_hint"
      exit 0 ;;
  esac
  if ! { printf 'job_id=%s\nrestarts=%s\n' "$job" "$((restarts + 1))" >"$restart_file.tmp" &&
          mv -f "$restart_file.tmp" "$restart_file"; }; then
    say "warning: could not write $restart_file"
  fi
  say "decision: $1: requeueing job $job (restart $((restarts + 1)) of at most $max_restarts)"
  if scontrol requeue "$job"; then
    exit 0
  fi
  say "error: 'scontrol requeue $job' failed: the job ends here; $resubmit_hint"
  exit 1
}

if [[ $state == finished ]]; then
  if (( status == 0 )); then
    say "decision: the run finished: done, exit 0"
    exit 0
  fi
  say "decision: run_state is 'finished' but plugflow exited with status $status: not requeueing, exit $status"
  exit "$status"
fi
if [[ $state == failed ]] || (( status == 2 || status == 3 )); then
  case $status in
    2) why="bad input" ;;
    3) why="numerical failure" ;;
    0) why="run_state 'failed' with exit status 0"; status=1 ;;
    *) why="error (e.g. I/O)" ;;
  esac
  say "decision: plugflow failed ($why, status $status, run_state '$state'): not requeueing; see $dir/log.txt and the messages above; exit $status"
  exit "$status"
fi
if [[ $state == interrupted && $status == 0 ]]; then
  requeue "plugflow checkpointed and stopped (run_state 'interrupted')"
fi
if has_checkpoint; then
  requeue "plugflow ended unexpectedly (status $status, run_state '$state'), a checkpoint exists"
fi
(( status == 0 )) && status=1
say "decision: plugflow ended unexpectedly (run_state '$state') and $dir has no checkpoint: not requeueing, exit $status"
exit "$status"
