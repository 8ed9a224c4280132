#!/bin/bash
# pyflow ensemble on PBS Pro / OpenPBS / Torque: one MPI job (mpiexec), resumable,
# optionally resubmitting itself until the study is complete.  The same launch and
# resubmit logic as runs/slurm_ensemble.sh; worked examples in runs/README.md.
#
#   qsub runs/pbs_ensemble.sh                           # one job; resubmit by hand to resume
#   qsub -v RESUBMIT=1 runs/pbs_ensemble.sh             # a chain of jobs to the end
#
# Adapt before use (the #PBS lines below, or the qsub command line):
#   -A / -q                    your allocation and queue
#   select=N:ncpus=..:mpiprocs=..   nodes x ranks per node (NRANKS defaults to the
#                              lines of $PBS_NODEFILE, one per MPI process)
#   walltime                   the job's limit; may be shorter than the study
# and, with qsub -v NAME=value,... (defaults below):
#   VENV CONFIG OUT            the venv with pyflow and mpi4py, the study, the store
#   MPIEXEC                    the launcher: mpiexec of the MPI that mpi4py is built with
#                              (the venv's own MPICH wheel: $VENV/bin/mpiexec, the
#                              default; a site MPI: module load ...; MPIEXEC=mpiexec)
#   RESUBMIT=1                 queue a successor (afterany this job) while tasks remain;
#                              stops when the study is complete, when a job finished no
#                              task, on any refusal (exit 2), or after CHAIN_MAX jobs
#   STOP_MARGIN                seconds before the walltime at which the run is stopped
#                              (default 300): PBS itself sends SIGTERM only at the
#                              walltime and SIGKILL kill_delay seconds later, too late to
#                              checkpoint, merge and resubmit
#   LOG_EVERY                  seconds between progress lines (default 300)
#   SCRIPT                     this script's path for the successor (PBS may run a copy
#                              or feed the script on stdin; default runs/pbs_ensemble.sh
#                              under $PBS_O_WORKDIR)
#
# Stopping: at STOP_MARGIN before the walltime the script sends SIGTERM to mpiexec
# (again every 15 s until the run has ended), which passes it to every rank (MPICH's
# hydra does; check your site's mpiexec);
# pyflow checkpoints the tasks in flight, merges what finished into OUT and exits with
# 143; the next job resumes from there.
#PBS -N pyflow
#PBS -l select=1:ncpus=64:mpiprocs=64
#PBS -l walltime=02:00:00
#PBS -j oe
set -uo pipefail
cd "${PBS_O_WORKDIR:-.}"
VENV=${VENV:-$HOME/pyflow/.venv}
CONFIG=${CONFIG:-runs/yield_drag_full.toml}
OUT=${OUT:-yield_drag_full.h5}
MPIEXEC=${MPIEXEC:-$VENV/bin/mpiexec}
RESUBMIT=${RESUBMIT:-0}
STOP_MARGIN=${STOP_MARGIN:-300}
LOG_EVERY=${LOG_EVERY:-300}
CHAIN_MAX=${CHAIN_MAX:-100}
CHAIN_INDEX=${PYFLOW_CHAIN_INDEX:-1}
SCRIPT=${SCRIPT:-runs/pbs_ensemble.sh}
if [ -z "${NRANKS:-}" ] && [ -n "${PBS_NODEFILE:-}" ] && [ -r "$PBS_NODEFILE" ]; then
  NRANKS=$(wc -l < "$PBS_NODEFILE")
fi
NRANKS=${NRANKS:-64}
export OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1
# module load python mpi                          # site specific
PY="$VENV/bin/python"
say() { echo "pyflow batch [job ${PBS_JOBID:-?}, #$CHAIN_INDEX]: $*" >&2; }
[ -x "$PY" ] || { say "error: no python in VENV=$VENV"; exit 2; }

# finished and total tasks of OUT ("0 0" before the first run has created it)
count_tasks() {     # "FINISHED TOTAL" (a search's total: FINISHED + 1 until it ends)
  "$PY" -m pyflow.ensemble summary "$OUT" --counts 2>/dev/null || echo "0 0"
}

hms() { local h m s; IFS=: read -r h m s <<< "$1"; echo $(( 10#$h * 3600 + 10#$m * 60 + 10#$s )); }

# seconds left until this job's walltime minus STOP_MARGIN ("" if unknown)
budget() {
  local info limit used=0
  [ -n "${PBS_JOBID:-}" ] || return 0
  if [ -n "${PBS_WALLTIME:-}" ]; then                      # Torque: the limit in seconds
    limit=$PBS_WALLTIME
  else
    info=$(qstat -f "$PBS_JOBID" 2>/dev/null) || return 0
    limit=$(sed -n 's/^ *Resource_List.walltime = //p' <<< "$info")
    [ -n "$limit" ] || return 0
    limit=$(hms "$limit")
    used=$(sed -n 's/^ *resources_used.walltime = //p' <<< "$info")
    used=$([ -n "$used" ] && hms "$used" || echo 0)
  fi
  echo $(( limit - used - STOP_MARGIN ))
}

read -r before total < <(count_tasks)
run=("$MPIEXEC" -n "$NRANKS" "$PY" -m pyflow.ensemble "$CONFIG" -o "$OUT" --log-every "$LOG_EVERY")
left=$(budget)
if [ -n "$left" ] && [ "$left" -le 0 ]; then
  say "error: the walltime leaves no time after STOP_MARGIN=$STOP_MARGIN s"; exit 2
fi
"${run[@]}" &
pid=$!
timer=""
if [ -n "$left" ]; then
  say "$before tasks finished before this job; stopping the run in $left s"
  ( trap 'kill "${s:-}" 2>/dev/null; exit 0' TERM
    sleep "$left" & s=$!; wait "$s"
    say "time budget used up: sending SIGTERM to the ranks"
    while :; do     # mpiexec hands it to every rank; again every 15 s (as the SLURM script)
      kill -TERM "$pid" 2>/dev/null || exit 0
      sleep 15 & s=$!; wait "$s"
    done ) &
  timer=$!
else
  say "$before tasks finished before this job; its walltime is unknown: no early stop"
fi
wait "$pid"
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
  say "not resubmitting: this job finished no task (a task longer than a job? raise walltime)"
  exit 1
fi
if [ "$CHAIN_INDEX" -ge "$CHAIN_MAX" ]; then
  say "not resubmitting: CHAIN_MAX=$CHAIN_MAX jobs reached"; exit "$rc"
fi
vars="VENV=$VENV,CONFIG=$CONFIG,OUT=$OUT,MPIEXEC=$MPIEXEC,NRANKS=$NRANKS,RESUBMIT=1"
vars+=",STOP_MARGIN=$STOP_MARGIN,LOG_EVERY=$LOG_EVERY,CHAIN_MAX=$CHAIN_MAX,SCRIPT=$SCRIPT"
vars+=",PYFLOW_CHAIN_INDEX=$(( CHAIN_INDEX + 1 ))"
if next=$(qsub -W "depend=afterany:$PBS_JOBID" -v "$vars" "$SCRIPT"); then
  say "queued job $next to resume after this one"; exit 0
fi
say "error: qsub of the successor failed; resubmit by hand to resume"; exit 1
