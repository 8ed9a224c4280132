#!/bin/bash
# pyflow ensemble on PBS Pro / OpenPBS (mpiexec starts one MPI rank per core).
#
# Adapt before use:
#   -A / -q                    your allocation and queue
#   select=...:ncpus=..:mpiprocs=..   nodes x ranks per node; NRANKS below must match
#   walltime                   may be shorter than the study: resubmit to resume
#   VENV, CONFIG, OUT          below or with qsub -v VENV=...,CONFIG=...,OUT=...
#   module load ...            your site's Python >= 3.10 and MPI (build mpi4py against it)
#
# At the walltime PBS sends SIGTERM, then SIGKILL after kill_delay (often 10 s or more):
# pyflow checkpoints the tasks in flight and exits; anything a SIGKILL interrupts loses at
# most the work since each task's last checkpoint. Rerunning the same command resumes.
#PBS -N pyflow
#PBS -l select=1:ncpus=64:mpiprocs=64
#PBS -l walltime=02:00:00
#PBS -j oe
set -euo pipefail
cd "${PBS_O_WORKDIR:-.}"
VENV=${VENV:-$HOME/pyflow/.venv}
CONFIG=${CONFIG:-runs/yield_drag_full.toml}
OUT=${OUT:-yield_drag_full.h5}
NRANKS=${NRANKS:-64}
export OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1
# module load python mpi                          # site specific
mpiexec -n "$NRANKS" "$VENV/bin/python" -m pyflow.ensemble "$CONFIG" -o "$OUT" --log-every 300
