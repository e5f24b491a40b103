#!/usr/bin/env bash
# System tools the test suite needs (none yet beyond Python packages).
# Later checks (Blender, Chromium, the glTF validator) are installed here,
# so that `make test` stays the whole set-up.
set -euo pipefail
exit 0
