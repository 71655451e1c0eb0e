"""``python -m sitl``: the SITL boat (the same as ``slalom sitl``)."""

import sys

from sitl.cli import main

sys.exit(main())
