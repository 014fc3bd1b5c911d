"""``python -m bench.cli``: the same as ``dcm-bench``."""

import sys

from bench.cli import main

sys.exit(main())
