#!/usr/bin/env bash
# Tests tools/slurm/plugflow.sbatch without Slurm: a stub scontrol (records
# its arguments, answers `show job` with $STUB_JOB_STATE) and a stub plugflow
# (writes run_state and checkpoints like the real one; behaviour per scenario
# from $STUB_MODE) stand in for the real programs.
#
#   bash tests/slurm/test_sbatch.sh [path/to/plugflow.sbatch]
#
# Exits non-zero if any check fails; the last line is "N passed, N failed".
set -uo pipefail

here=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
SBATCH=${1:-$here/../../tools/slurm/plugflow.sbatch}
[[ -f $SBATCH ]] || { echo "no job script at $SBATCH"; echo "0 passed, 1 failed"; exit 1; }
SBATCH=$(cd "$(dirname "$SBATCH")" && pwd)/$(basename "$SBATCH")

T=$(mktemp -d "${TMPDIR:-/tmp}/plugflow-sbatch-test.XXXXXX")
trap 'rm -rf "$T"' EXIT
mkdir -p "$T/bin"

# ------------------------------------------------------------------ stubs
cat >"$T/bin/scontrol" <<'EOF'
#!/usr/bin/env bash
echo "$*" >>"$SCONTROL_LOG"
case $1 in
  show) echo "JobId=$3 JobName=plugflow UserId=u(1) JobState=${STUB_JOB_STATE:-RUNNING} Reason=None Requeue=1 Restarts=${SLURM_RESTART_COUNT:-0}" ;;
  requeue) exit "${STUB_REQUEUE_STATUS:-0}" ;;
esac
EOF

cat >"$T/bin/plugflow" <<'EOF'
#!/usr/bin/env bash
# Stub plugflow: the command-line contract of the real one, no physics.
echo "argv: $*" >>"$STUB_PLUGFLOW_LOG"
note() { echo "$*" >>"$STUB_PLUGFLOW_LOG"; }
cmd=${1:-}; shift
dir='' scene='' overwrite=0
case $cmd in
  run)
    scene=${1:-}; shift
    while (($#)); do
      case $1 in -o) dir=$2; shift 2 ;; --threads) shift 2 ;; --overwrite) overwrite=1; shift ;; *) shift ;; esac
    done
    [[ -f $scene ]] || { echo "plugflow: $scene: no such file" >&2; exit 2; }
    if [[ -d $dir && -n $(ls -A "$dir") && $overwrite == 0 ]]; then
      echo "plugflow: $dir is not empty (use --overwrite)" >&2; exit 2
    fi ;;
  resume)
    dir=${1:-}
    compgen -G "$dir/checkpoints/ckpt_*.bin" >/dev/null ||
      { echo "plugflow: no valid checkpoint in $dir" >&2; echo failed >"$dir/run_state"; exit 2; } ;;
  *) echo "plugflow: unknown command '$cmd'" >&2; exit 2 ;;
esac
mkdir -p "$dir/checkpoints"
echo running >"$dir/run_state"
ckpt() { : >"$dir/checkpoints/ckpt_$1.bin"; note "checkpoint $1"; }
case ${STUB_MODE:-finish} in
  finish)    ckpt 100; echo finished >"$dir/run_state"; exit 0 ;;
  interrupt) ckpt 100; echo interrupted >"$dir/run_state"; exit 0 ;;
  badinput)  echo failed >"$dir/run_state"; echo "plugflow: scene.toml:3: bad key" >&2; exit 2 ;;
  numfail)   ckpt 100; echo failed >"$dir/run_state"; echo "plugflow: NaN at step 123" >&2; exit 3 ;;
  crash)     ckpt 100; kill -KILL $$ ;;
  crash0)    kill -KILL $$ ;;
  sleep)
    on_term() {
      note "got TERM"
      sleep 0.3   # a checkpoint takes a while; the job script must wait for it
      ckpt 200; echo interrupted >"$dir/run_state"
      echo "plugflow: interrupted; resume with: plugflow resume $dir" >&2
      exit 0
    }
    trap on_term TERM
    trap 'note "got USR1"; ckpt 150' USR1
    : >"$dir/.stub_started"
    for ((i = 0; i < ${STUB_TICKS:-100}; i++)); do sleep 0.05 & wait $!; done
    ckpt 300; echo finished >"$dir/run_state"; exit 0 ;;
esac
EOF
chmod +x "$T/bin/scontrol" "$T/bin/plugflow"
echo 'grains = 10' >"$T/scene.toml"

# ------------------------------------------------------------------ harness
pass=0 fail=0 case_name='' C=''
begin() {  # begin NAME: fresh case directory, clean Slurm-ish environment
  case_name=$1 C=$T/$1
  mkdir -p "$C"
  export SCONTROL_LOG=$C/scontrol.log STUB_PLUGFLOW_LOG=$C/plugflow.log
  : >"$SCONTROL_LOG"; : >"$STUB_PLUGFLOW_LOG"
  export PATH="$T/bin:$PATH" PLUGFLOW_BIN=$T/bin/plugflow
  export SLURM_JOB_ID=4242 SLURM_CPUS_PER_TASK=4 SLURM_SUBMIT_DIR=$C
  unset SLURM_RESTART_COUNT PLUGFLOW_MAX_RESTARTS PLUGFLOW_SCENE PLUGFLOW_DIR \
        STUB_MODE STUB_TICKS STUB_JOB_STATE STUB_REQUEUE_STATUS OMP_NUM_THREADS
}
run_job() {  # run_job ARGS...: the job script in the foreground; sets $rc
  (cd "$C" && bash "$SBATCH" "$@") >"$C/out" 2>&1
  rc=$?
}
start_job() {  # start_job ARGS...: in the background, once plugflow is up; sets $job_pid
  set -m   # own process group, and SIGINT not ignored (as under slurmstepd)
  (cd "$C" && exec bash "$SBATCH" "$@") >"$C/out" 2>&1 &
  job_pid=$!
  set +m
  for ((i = 0; i < 100; i++)); do [[ -e $C/run/.stub_started ]] && return 0; sleep 0.05; done
  echo "  (plugflow stub did not start within 5 s)"
}
finish_job() { wait "$job_pid"; rc=$?; }
ok() {  # ok DESCRIPTION COMMAND...
  local d=$1; shift
  if "$@"; then
    pass=$((pass + 1)); echo "ok   $case_name: $d"
  else
    fail=$((fail + 1)); echo "FAIL $case_name: $d"
    echo "  --- job output ---";      sed 's/^/  | /' "$C/out" 2>/dev/null
    echo "  --- plugflow stub log ---"; sed 's/^/  | /' "$C/plugflow.log" 2>/dev/null
    echo "  --- scontrol log ---";    sed 's/^/  | /' "$C/scontrol.log" 2>/dev/null
  fi
}
has()       { grep -q -e "$2" "$1"; }           # has FILE REGEX
lacks()     { ! grep -q -e "$2" "$1"; }
rc_is()     { [[ $rc == "$1" ]]; }
requeued()  { grep -qx "requeue 4242" "$C/scontrol.log"; }
not_requeued() { ! grep -q "^requeue" "$C/scontrol.log"; }
state_is()  { [[ $(cat "$C/run/run_state" 2>/dev/null) == "$1" ]]; }

# ------------------------------------------------------------------ scenarios
begin fresh-start
run_job "$T/scene.toml" run
ok "runs 'plugflow run SCENE -o DIR --threads \$SLURM_CPUS_PER_TASK'" has "$C/plugflow.log" "^argv: run $T/scene.toml -o run --threads 4\$"
ok "finished -> exit 0" rc_is 0
ok "finished -> no requeue" not_requeued
ok "prints the decision" has "$C/out" "decision: fresh start"
ok "prints 'done'" has "$C/out" "decision: the run finished: done"

begin env-vars
export PLUGFLOW_SCENE=$T/scene.toml PLUGFLOW_DIR=run
run_job
ok "PLUGFLOW_SCENE and PLUGFLOW_DIR instead of arguments" has "$C/plugflow.log" "^argv: run $T/scene.toml -o run --threads 4\$"
ok "exit 0" rc_is 0

begin resume-checkpoint
mkdir -p "$C/run/checkpoints"; : >"$C/run/checkpoints/ckpt_50.bin"
run_job "$T/scene.toml" run
ok "existing checkpoint -> 'plugflow resume DIR'" has "$C/plugflow.log" "^argv: resume run --threads 4\$"
ok "never 'run' over an existing run" lacks "$C/plugflow.log" "^argv: run"
ok "says the scene is ignored" has "$C/out" "ignoring the scene"
ok "exit 0, no requeue" eval 'rc_is 0 && not_requeued'

begin resume-run-state-only
mkdir -p "$C/run"; echo running >"$C/run/run_state"; mkdir -p "$C/run/checkpoints"; : >"$C/run/checkpoints/ckpt_7.bin"
run_job run
ok "DIR only (node crash left run_state 'running') -> resume" has "$C/plugflow.log" "^argv: resume run --threads 4\$"

begin already-finished
mkdir -p "$C/run/checkpoints"; : >"$C/run/checkpoints/ckpt_9.bin"; echo finished >"$C/run/run_state"
run_job "$T/scene.toml" run
ok "run_state 'finished' at start -> plugflow not started" eval '[[ ! -s $C/plugflow.log ]]'
ok "exit 0, no requeue" eval 'rc_is 0 && not_requeued'
ok "says so" has "$C/out" "nothing to do"

begin interrupted
export STUB_MODE=interrupt
run_job "$T/scene.toml" run
ok "interrupted -> scontrol requeue \$SLURM_JOB_ID" requeued
ok "exit 0" rc_is 0
ok "restart counted in DIR/.slurm_restarts" eval 'grep -qx "restarts=1" "$C/run/.slurm_restarts" && grep -qx "job_id=4242" "$C/run/.slurm_restarts"'
ok "prints the decision" has "$C/out" "decision: plugflow checkpointed and stopped.*requeueing job 4242"
# the requeued job runs the same script again: it resumes
export STUB_MODE=finish SLURM_RESTART_COUNT=1
run_job "$T/scene.toml" run
ok "the requeued job resumes" has "$C/plugflow.log" "^argv: resume run --threads 4\$"
ok "and finishes without another requeue" eval 'rc_is 0 && [[ $(grep -c "^requeue" "$C/scontrol.log") == 1 ]]'

begin sigterm
export STUB_MODE=sleep STUB_TICKS=200
start_job "$T/scene.toml" run
kill -TERM "$job_pid"
finish_job
ok "TERM to the job script is forwarded to plugflow" has "$C/plugflow.log" "^got TERM\$"
ok "says it forwards and waits" has "$C/out" "got SIGTERM: sending SIGTERM to plugflow.*waiting for its checkpoint"
ok "plugflow checkpointed" eval '[[ -e $C/run/checkpoints/ckpt_200.bin ]] && state_is interrupted'
ok "the job requeues after the checkpoint" requeued
ok "exit 0" rc_is 0

begin sigusr1
export STUB_MODE=sleep STUB_TICKS=20
start_job "$T/scene.toml" run
kill -USR1 "$job_pid"
finish_job
ok "USR1 is forwarded: plugflow checkpoints and carries on" eval 'has "$C/plugflow.log" "^got USR1\$" && [[ -e $C/run/checkpoints/ckpt_150.bin ]]'
ok "run goes on to finish; no requeue, exit 0" eval 'state_is finished && not_requeued && rc_is 0'

begin sigint-stop
export STUB_MODE=sleep STUB_TICKS=200
start_job "$T/scene.toml" run
kill -INT "$job_pid"
finish_job
ok "INT -> plugflow gets TERM and checkpoints" eval 'has "$C/plugflow.log" "^got TERM\$" && state_is interrupted'
ok "INT -> no requeue, exit 0" eval 'not_requeued && rc_is 0'
ok "says why" has "$C/out" "SIGINT asked to stop: not requeueing"

begin numerical-failure
export STUB_MODE=numfail
run_job "$T/scene.toml" run
ok "failed with status 3 -> exit 3" rc_is 3
ok "failed -> no requeue" not_requeued
ok "says so" has "$C/out" "decision: plugflow failed (numerical failure, status 3"

begin bad-input
export STUB_MODE=badinput
run_job "$T/scene.toml" run
ok "bad input -> exit 2, no requeue" eval 'rc_is 2 && not_requeued'

begin restart-limit
export STUB_MODE=interrupt SLURM_RESTART_COUNT=50
run_job "$T/scene.toml" run
ok "SLURM_RESTART_COUNT=50 (default limit 50) -> no requeue" not_requeued
ok "exit 0, clear message" eval 'rc_is 0 && has "$C/out" "restart limit is reached (50 of PLUGFLOW_MAX_RESTARTS=50): not requeueing"'

begin restart-limit-file
export STUB_MODE=interrupt PLUGFLOW_MAX_RESTARTS=2
mkdir -p "$C/run/checkpoints"; : >"$C/run/checkpoints/ckpt_9.bin"; echo interrupted >"$C/run/run_state"
printf 'job_id=4242\nrestarts=1\n' >"$C/run/.slurm_restarts"
run_job run
ok "count from DIR/.slurm_restarts below the limit -> requeue, count 2" eval 'requeued && grep -qx "restarts=2" "$C/run/.slurm_restarts"'
: >"$SCONTROL_LOG"
run_job run
ok "count from DIR/.slurm_restarts at PLUGFLOW_MAX_RESTARTS=2 -> no requeue" eval 'not_requeued && has "$C/out" "restart limit is reached (2 of PLUGFLOW_MAX_RESTARTS=2)"'
export SLURM_JOB_ID=5151
run_job run
ok "a new submission (other job id) starts counting again" grep -qx "requeue 5151" "$C/scontrol.log"
export SLURM_JOB_ID=4242 SLURM_RESTART_COUNT=3
run_job run
ok "more restarts than the limit -> plugflow not started, exit 1" eval 'rc_is 1 && has "$C/out" "restart limit exceeded"'

begin crash-with-checkpoint
export STUB_MODE=crash
run_job "$T/scene.toml" run
ok "plugflow killed (status 137), checkpoint exists -> requeue" eval 'requeued && rc_is 0'
ok "says so" has "$C/out" "ended unexpectedly (status 137"

begin crash-without-checkpoint
export STUB_MODE=crash0
run_job "$T/scene.toml" run
ok "plugflow killed before any checkpoint -> no requeue, exit 137" eval 'not_requeued && rc_is 137'

begin scancel
export STUB_MODE=interrupt STUB_JOB_STATE=COMPLETING
run_job "$T/scene.toml" run
ok "Slurm already ending the job (scancel) -> no requeue, exit 0" eval 'not_requeued && rc_is 0 && has "$C/out" "JobState=COMPLETING"'

begin requeue-fails
export STUB_MODE=interrupt STUB_REQUEUE_STATUS=1
run_job "$T/scene.toml" run
ok "scontrol requeue fails -> exit 1 with a message" eval 'rc_is 1 && has "$C/out" "scontrol requeue 4242. failed"'

begin not-under-slurm
export STUB_MODE=interrupt
unset SLURM_JOB_ID SLURM_CPUS_PER_TASK SLURM_SUBMIT_DIR
run_job "$T/scene.toml" run
ok "no SLURM_JOB_ID -> no threads flag, no requeue, exit 0" eval 'has "$C/plugflow.log" "^argv: run $T/scene.toml -o run\$" && not_requeued && rc_is 0'

begin default-bin
# Run in place in a repository: build/plugflow next to tools/slurm/.
mkdir -p "$C/repo/tools/slurm" "$C/repo/build" "$C/spool"
cp "$SBATCH" "$C/repo/tools/slurm/plugflow.sbatch"
cp "$T/bin/plugflow" "$C/repo/build/plugflow"
cp "$SBATCH" "$C/spool/slurm_script"
unset PLUGFLOW_BIN
export SLURM_SUBMIT_DIR=$C/elsewhere
(cd "$C" && bash "$C/repo/tools/slurm/plugflow.sbatch" "$T/scene.toml" run) >"$C/out" 2>&1; rc=$?
ok "PLUGFLOW_BIN unset -> build/plugflow of the script's repository" eval 'rc_is 0 && has "$C/out" "plugflow: $C/repo/tools/slurm/../../build/plugflow"'
# Under Slurm the script is a copy in the spool directory: use $SLURM_SUBMIT_DIR.
export SLURM_SUBMIT_DIR=$C/repo
(cd "$C" && bash "$C/spool/slurm_script" "$T/scene.toml" run2) >"$C/out" 2>&1; rc=$?
ok "spool copy -> \$SLURM_SUBMIT_DIR/build/plugflow" eval 'rc_is 0 && has "$C/out" "plugflow: $C/repo/build/plugflow"'
export SLURM_SUBMIT_DIR=$C/elsewhere
(cd "$C" && bash "$C/spool/slurm_script" "$T/scene.toml" run3) >"$C/out" 2>&1; rc=$?
ok "no executable anywhere -> exit 1, says to set PLUGFLOW_BIN" eval 'rc_is 1 && has "$C/out" "set PLUGFLOW_BIN"'

begin usage
run_job
ok "no DIR -> exit 2 with usage" eval 'rc_is 2 && has "$C/out" "no run directory"'
run_job fresh-dir
ok "fresh DIR without a scene -> exit 2, plugflow not started" eval 'rc_is 2 && [[ ! -s $C/plugflow.log ]]'

echo "$pass passed, $fail failed"
((fail == 0))
