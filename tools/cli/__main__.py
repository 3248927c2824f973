"""``python -m tools.cli``: the ``abs-bench`` command."""

import sys

from tools.cli import main

sys.exit(main())
