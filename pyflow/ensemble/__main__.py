from .. import _threads  # noqa: F401  (before numpy: one core per process)

import sys

from .driver import main

sys.exit(main())
