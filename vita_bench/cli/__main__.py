"""``python -m vita_bench.cli`` is the ``vita-bench`` command."""

import sys

from vita_bench.cli.app import main

sys.exit(main())
