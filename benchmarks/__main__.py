"""``python -m benchmarks``: the default set into BENCHMARKS.md; ``python -m benchmarks NAME``: one."""

import sys

from benchmarks.runner import main

sys.exit(main())
