"""``python -m flights`` is the ``uavdepth`` command."""

import sys

from flights.cli import main

sys.exit(main())
