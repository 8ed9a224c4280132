"""Command entry point: ``python -m pyflow.stability`` runs pyflow.studies.stability (see there)."""
from . import _threads  # noqa: F401  (before numpy: one core per process)

import sys

from .studies.stability import *  # noqa: F401,F403  (the study's public names)
from .studies.stability import main

if __name__ == "__main__":
    sys.exit(main())
