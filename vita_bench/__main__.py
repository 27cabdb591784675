"""``python -m vita_bench`` is the ``vita-bench`` command (sweep jobs run it this way)."""

import sys

from vita_bench.cli import main

sys.exit(main())
