#!/bin/bash
# pyflow ensemble on SLURM (srun starts one MPI rank per task).
#
# Adapt before use:
#   --account / --partition    your allocation
#   --ntasks                   ranks; the tasks of one study are independent, so any number
#                              up to the task count works (see runs/README.md for costs)
#   --time                     wall-clock limit; the run may be shorter than the study:
#                              resubmit the same script to resume where it stopped
#   VENV, CONFIG, OUT          below or as environment variables (sbatch --export=...)
#   module load ...            your site's Python >= 3.10 and MPI; build mpi4py against
#                              that MPI (pip install --no-binary mpi4py mpi4py) rather
#                              than using the mpich wheel of the README's venv
#
# SLURM sends SIGTERM to every rank at the time limit (--signal asks for it 5 minutes
# early): pyflow checkpoints the tasks in flight, merges what finished into OUT and exits
# with code 143. Rerunning the same command resumes.
#SBATCH --job-name=pyflow
#SBATCH --ntasks=64
#SBATCH --cpus-per-task=1
#SBATCH --time=02:00:00
#SBATCH --signal=TERM@300
#SBATCH --output=%x-%j.log
set -euo pipefail
VENV=${VENV:-$HOME/pyflow/.venv}
CONFIG=${CONFIG:-runs/yield_drag_full.toml}
OUT=${OUT:-yield_drag_full.h5}
export OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1   # one core per rank: no BLAS threads
# module load python mpi                          # site specific
srun "$VENV/bin/python" -m pyflow.ensemble "$CONFIG" -o "$OUT" --log-every 300
