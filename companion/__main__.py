"""``python -m companion``: the ``slalom`` command."""

import sys

from companion.app.cli import main

sys.exit(main())
