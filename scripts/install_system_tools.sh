#!/usr/bin/env bash
# System tools the test suite needs, installed by `make test` so that a fresh
# machine needs nothing by hand:
#   - Blender (Debian package, with python3-numpy for its glTF importer)
#     imports our BVH and glTF exports;
#   - Chromium (Debian package) opens the HTML report headless;
#   - tools/js: the Khronos glTF validator and three.js from npm (lockfile).
# Each step is skipped when already done. Set ARTRAJ_SKIP_SYSTEM_TOOLS=1 to
# skip all of it (the tests that need a tool then skip and say why).
set -euo pipefail
cd "$(dirname "$0")/.."

if [[ "${ARTRAJ_SKIP_SYSTEM_TOOLS:-0}" == "1" ]]; then
    echo "install_system_tools: skipped (ARTRAJ_SKIP_SYSTEM_TOOLS=1)"
    exit 0
fi

need=()
command -v blender >/dev/null 2>&1 || need+=(blender)
command -v chromium >/dev/null 2>&1 || need+=(chromium)
# Blender's glTF importer needs numpy in the system Python that Debian's
# Blender runs on (a Recommends, so --no-install-recommends leaves it out).
dpkg -s python3-numpy >/dev/null 2>&1 || need+=(python3-numpy)
if ((${#need[@]})); then
    if [[ "$(id -u)" != "0" ]]; then
        SUDO=sudo
    else
        SUDO=
    fi
    echo "install_system_tools: apt-get install ${need[*]} (once; a few minutes)"
    $SUDO apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "${need[@]}" >/dev/null
fi

if [[ ! -f tools/js/node_modules/.package-lock.json ]] || [[ tools/js/package-lock.json -nt tools/js/node_modules/.package-lock.json ]]; then
    echo "install_system_tools: npm ci in tools/js"
    (cd tools/js && npm ci --no-audit --no-fund --loglevel=error)
fi
