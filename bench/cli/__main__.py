"""``python -m bench.cli``: the same as ``dcm-bench``."""

import sys

from . import main

sys.exit(main())
