"""``python -m suite``: the ``aobench`` command."""

import sys

from suite.cli import main

sys.exit(main())
