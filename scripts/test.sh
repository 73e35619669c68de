#!/usr/bin/env bash
# One command from a fresh Debian 12 machine to a tested build: install what is missing,
# build, and run the whole test suite.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/install-deps.sh
scripts/build.sh
ctest --test-dir build --output-on-failure -j "$(nproc)" --timeout 900
