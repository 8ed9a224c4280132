#!/bin/bash
# pyflow ensemble on SLURM: one MPI job of --ntasks ranks (srun), resumable, optionally
# resubmitting itself until the study is complete.  Worked examples: runs/README.md.
#
#   sbatch runs/slurm_ensemble.sh                       # one job; resubmit by hand to resume
#   sbatch --export=ALL,RESUBMIT=1 runs/slurm_ensemble.sh   # a chain of jobs to the end
#
# Adapt before use (the #SBATCH lines below, or the sbatch command line):
#   --account / --partition    your allocation
#   --ntasks                   ranks; tasks are independent, so any number up to the task
#                              count works (runs/README.md: costs)
#   --time                     the job's wall-clock limit; may be shorter than the study
# and, as environment variables (exported by sbatch; defaults below):
#   VENV CONFIG OUT            the venv with pyflow and mpi4py, the study, the store
#   SRUN_MPI                   the one switch for the MPI: pmi2 (default) for the MPICH
#                              wheel of the README's venv; pmix for a site Open MPI;
#                              "default" for the cluster's MpiDefault (srun --mpi=list).
#                              With a site MPI, build the venv's mpi4py against it:
#                              module load python mpi; pip install --no-binary mpi4py mpi4py
#   RESUBMIT=1                 queue a successor (afterany this job) while tasks remain;
#                              stops when the study is complete, when a job finished no
#                              task, on any refusal (exit 2), or after CHAIN_MAX jobs
#   STOP_MARGIN                seconds before the time limit at which the run is stopped
#                              (default 300, as --signal below): room to checkpoint, merge
#                              and resubmit before SLURM kills the job
#   LOG_EVERY                  seconds between progress lines (default 300)
#
# Stopping: at STOP_MARGIN before the limit the script has SLURM send SIGTERM to every
# rank (scancel --signal=TERM, again every 15 s until the run has ended); --signal=TERM@300
# does the same from SLURM itself (a second line in case the job's end time cannot be
# read).  pyflow checkpoints the tasks in flight, merges what finished into OUT and exits
# with 143; the next job resumes from there.
# A resubmitted job reads its options back from this job (ntasks, nodes, time, partition,
# account, qos, name); put anything else (--signal, --output, --mail-*) in the #SBATCH
# lines below or in SBATCH_* environment variables, not on the first sbatch command line.
# With --time shorter than STOP_MARGIN + 60 s, lower both STOP_MARGIN and --signal.
#SBATCH --job-name=pyflow
#SBATCH --ntasks=64
#SBATCH --cpus-per-task=1
#SBATCH --time=02:00:00
#SBATCH --signal=TERM@300
#SBATCH --output=%x-%j.log
set -uo pipefail
VENV=${VENV:-$HOME/pyflow/.venv}
CONFIG=${CONFIG:-runs/yield_drag_full.toml}
OUT=${OUT:-yield_drag_full.h5}
SRUN_MPI=${SRUN_MPI:-pmi2}
RESUBMIT=${RESUBMIT:-0}
STOP_MARGIN=${STOP_MARGIN:-300}
LOG_EVERY=${LOG_EVERY:-300}
CHAIN_MAX=${CHAIN_MAX:-100}
CHAIN_INDEX=${PYFLOW_CHAIN_INDEX:-1}
export OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1   # one core per rank: no BLAS threads
# module load python mpi                          # site specific
PY="$VENV/bin/python"
say() { echo "pyflow batch [job ${SLURM_JOB_ID:-?}, #$CHAIN_INDEX]: $*" >&2; }
[ -x "$PY" ] || { say "error: no python in VENV=$VENV"; exit 2; }

# finished and total tasks of OUT ("0 0" before the first run has created it)
count_tasks() {     # "FINISHED TOTAL" (a search's total: FINISHED + 1 until it ends)
  "$PY" -m pyflow.ensemble summary "$OUT" --counts 2>/dev/null || echo "0 0"
}

# seconds left until this job's end time minus STOP_MARGIN ("" if unknown or unlimited)
budget() {
  local end
  [ -n "${SLURM_JOB_ID:-}" ] || return 0
  end=$(squeue -h -j "$SLURM_JOB_ID" -o %e 2>/dev/null) || return 0
  end=$(date -d "$end" +%s 2>/dev/null) || return 0
  echo $(( end - $(date +%s) - STOP_MARGIN ))
}

read -r before total < <(count_tasks)
# --kill-on-bad-exit=1: a rank that dies (its node lost, killed) ends the whole step at
# once instead of leaving the others waiting for it until the time limit; the next job
# names the task it held and continues from the checkpoints.
case "$SRUN_MPI" in
  default) run=(srun --kill-on-bad-exit=1) ;;
  *)       run=(srun --kill-on-bad-exit=1 --mpi="$SRUN_MPI") ;;
esac
run+=("$PY" -m pyflow.ensemble "$CONFIG" -o "$OUT" --log-every "$LOG_EVERY")
# The job's own clock: SIGTERM to every rank at STOP_MARGIN before the end, as
# --signal does (scancel --signal reaches the tasks; a TERM sent to srun itself would
# make srun kill the step after KillWait, before the ranks have checkpointed).
left=$(budget)
timer=""
if [ -n "$left" ]; then
  if [ "$left" -le 0 ]; then
    say "error: the time limit leaves no time after STOP_MARGIN=$STOP_MARGIN s"; exit 2
  fi
  say "$before tasks finished before this job; stopping the run in $left s"
  ( trap 'kill "${s:-}" 2>/dev/null; exit 0' TERM
    sleep "$left" & s=$!; wait "$s"
    say "time budget used up: sending SIGTERM to the ranks"
    while :; do     # and again every 15 s: harmless to a rank that is stopping, it ends
      scancel --signal=TERM "$SLURM_JOB_ID"    # one that hangs after its clean stop
      sleep 15 & s=$!; wait "$s"
    done ) &
  timer=$!
else
  say "$before tasks finished before this job; its end time is unknown: relying on --signal"
fi
"${run[@]}"
rc=$?
[ -n "$timer" ] && kill "$timer" 2>/dev/null
read -r after total < <(count_tasks)
say "the run exited with $rc; $after of $total tasks finished ($(( after - before )) in this job)"

# complete whatever the exit code: a rank may be ended by a late SIGTERM after the last task
if [ "$rc" = 0 ] || { [ "$total" -gt 0 ] && [ "$after" -ge "$total" ]; }; then
  if [ "$rc" = 3 ]; then
    say "the study is complete, with failed or unstable tasks (listed above): not resubmitting"
    exit 3
  fi
  say "the study is complete"; exit 0
fi
# every other way out says that the study is not complete and what to do
[ "$rc" = 0 ] && rc=1
if [ "$rc" = 2 ]; then
  say "the study is not complete: the run was refused (see the error above); fix what it \
names, then submit this script again"
  exit 2
fi
if [ "$total" = 0 ]; then
  say "the study is not complete: the run stopped before it had made $OUT (a signal or an \
error before the ranks started, see above); nothing was lost: submit this script again"
  exit "$rc"
fi
if [ "$rc" = 4 ]; then
  say "the study is not complete ($after of $total tasks): the store's file system is full \
(see the error above); free space, then submit this script again to resume"
  exit 4
fi
if [ "$RESUBMIT" != 1 ]; then
  say "the study is not complete ($after of $total tasks): submit this script again to \
resume (RESUBMIT=1 chains the jobs)"
  exit "$rc"
fi
if [ "$after" -le "$before" ]; then
  say "not resubmitting: this job finished no task (a task longer than a job? raise --time)"
  exit 1
fi
if [ "$CHAIN_INDEX" -ge "$CHAIN_MAX" ]; then
  say "not resubmitting: CHAIN_MAX=$CHAIN_MAX jobs reached"; exit "$rc"
fi
limit=$(squeue -h -j "$SLURM_JOB_ID" -o %l 2>/dev/null)
opts=(--parsable --dependency="afterany:$SLURM_JOB_ID" --job-name="$SLURM_JOB_NAME"
      --ntasks="$SLURM_NTASKS" --nodes="$SLURM_JOB_NUM_NODES" --chdir="$SLURM_SUBMIT_DIR"
      --export="ALL,PYFLOW_CHAIN_INDEX=$(( CHAIN_INDEX + 1 ))")
case "$limit" in ""|UNLIMITED|NOT_SET) ;; *) opts+=(--time="$limit") ;; esac
[ -n "${SLURM_JOB_PARTITION:-}" ] && opts+=(--partition="$SLURM_JOB_PARTITION")
[ -n "${SLURM_JOB_ACCOUNT:-}" ] && opts+=(--account="$SLURM_JOB_ACCOUNT")
[ -n "${SLURM_JOB_QOS:-}" ] && opts+=(--qos="$SLURM_JOB_QOS")
[ -n "${SLURM_CPUS_PER_TASK:-}" ] && opts+=(--cpus-per-task="$SLURM_CPUS_PER_TASK")
# $0 is SLURM's copy of the script this job runs: the successor runs the same text
if next=$(sbatch "${opts[@]}" "$0"); then
  say "queued job $next to resume after this one"; exit 0
fi
say "error: sbatch of the successor failed; resubmit by hand to resume"; exit 1
