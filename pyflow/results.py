"""Command entry point: ``python -m pyflow.results`` runs pyflow.studies.results (see there)."""
from . import _threads  # noqa: F401  (before numpy: one core per process)

import sys

from .studies.results import *  # noqa: F401,F403  (the study's public names)
from .studies.results import main

if __name__ == "__main__":
    sys.exit(main())
