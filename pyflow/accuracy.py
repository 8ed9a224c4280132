"""Command entry point: ``python -m pyflow.accuracy`` runs pyflow.studies.accuracy (see there)."""
from . import _threads  # noqa: F401  (before numpy: one core per process)

import sys

from .studies.accuracy import *  # noqa: F401,F403  (the study's public names)
from .studies.accuracy import main

if __name__ == "__main__":
    sys.exit(main())
