"""``python -m artraj``: the ``artraj`` command (:mod:`artraj.pipeline.cli`)."""

import sys

from artraj.pipeline.cli import main

sys.exit(main())
