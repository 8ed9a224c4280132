#!/usr/bin/env bash
# Install everything pyflow needs into ./.venv on a fresh Debian 12 machine (as root):
# Debian's gfortran (and g++, for the side-by-side benchmark of the seed authors' C++
# code, pyflow.studies.bench_seed) and ffmpeg (movies), then a venv with the build tools, MPICH and mpi4py from PyPI, and
# pyflow itself as an editable meson-python install (rebuilt on import when the
# Fortran or Python sources change).  Safe to run again: it only adds what is missing.
set -euo pipefail
cd "$(dirname "$0")/.."

if ! command -v gfortran >/dev/null 2>&1 || ! command -v g++ >/dev/null 2>&1; then
  if [ "$(id -u)" != 0 ]; then
    echo "install.sh: gfortran or g++ is missing; as root run: apt-get install -y gfortran g++" >&2
    exit 1
  fi
  apt-get update -qq
  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq gfortran g++ >/dev/null
fi

# ffmpeg encodes the movies (python -m pyflow.plot movie); without it a .gif goes
# through Pillow and an .mp4 is refused with a message
if ! command -v ffmpeg >/dev/null 2>&1; then
  if [ "$(id -u)" = 0 ]; then
    apt-get update -qq
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq ffmpeg >/dev/null
  else
    echo "install.sh: ffmpeg is missing (movies fall back to .gif through Pillow); as root run: apt-get install -y ffmpeg" >&2
  fi
fi

PY=${PYTHON:-python3}
[ -x .venv/bin/python ] || "$PY" -m venv .venv
export PATH="$PWD/.venv/bin:$PATH"      # meson-python's editable build needs the venv tools
pip_q() { .venv/bin/python -m pip install -q --disable-pip-version-check "$@"; }
pip_q --upgrade pip
pip_q meson-python meson ninja numpy
# the distribution was called pyflow before it became pyflow-foam: drop that editable
# install from this venv, or two loaders would map the package
if .venv/bin/python -m pip show -q pyflow >/dev/null 2>&1; then
  .venv/bin/python -m pip uninstall -y -q pyflow
fi
pip_q --no-build-isolation -e '.[mpi,test]'
.venv/bin/python -c "import pyflow, pyflow._kernels; print('pyflow', pyflow.__version__, 'installed in .venv')"
