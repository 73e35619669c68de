#!/usr/bin/env bash
# One command from a fresh Debian 12 machine to a result: install what is missing, build, and
# run sharpct on the built-in demo volume (or on the arguments given, e.g. a .nrrd file).
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/install-deps.sh
scripts/build.sh
build/sharpct run "$@" --write features,vertices,gradients -o sharpct-out
echo "sharpct: outputs in $(pwd)/sharpct-out: $(ls sharpct-out | tr '\n' ' ')"
