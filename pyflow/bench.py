"""Command entry point: ``python -m pyflow.bench`` runs pyflow.studies.bench (see there)."""
from . import _threads  # noqa: F401  (before numpy: one core per process)

import sys

from .studies.bench import *  # noqa: F401,F403  (the study's public names)
from .studies.bench import main

if __name__ == "__main__":
    sys.exit(main())
