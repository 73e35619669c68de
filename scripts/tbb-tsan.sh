#!/usr/bin/env bash
# Builds oneTBB with ThreadSanitizer from Debian's source package of the libtbb-dev installed
# (same version, Debian's patches) into build-tbb-tsan/prefix and prints the prefix. A
# sanitized program sees TBB's task stealing and the joins of its algorithms only when TBB
# itself is instrumented; with Debian's libtbb every task hand-off reads as a race. Needs root
# (or sudo) the first time to add a deb-src entry and install dpkg-dev; skips the build when
# the prefix is there.
set -euo pipefail
cd "$(dirname "$0")/.."
root="$(pwd)/build-tbb-tsan"
prefix="$root/prefix"
if [ -f "$prefix/lib/cmake/TBB/TBBConfig.cmake" ]; then
  echo "$prefix"
  exit 0
fi
SUDO=""
[ "$(id -u)" -eq 0 ] || SUDO="sudo"
package="$(dpkg-query -W -f='${source:Package}' libtbb-dev)"
version="$(dpkg-query -W -f='${source:Version}' libtbb-dev)"
mkdir -p "$root"
cd "$root"
rm -rf src
if ! apt-get source --download-only "$package=$version" >/dev/null 2>&1; then
  # No deb-src entry: add one beside the first binary entry, for the same mirror and suites.
  echo "sharpct: adding a deb-src entry to fetch $package $version" >&2
  first="$(awk 'BEGIN { RS = "" } /(^|\n)Types:[^\n]*deb/ { print; exit }' /etc/apt/sources.list.d/*.sources 2>/dev/null || true)"
  if [ -n "$first" ]; then
    printf '%s\n' "$first" | grep -v '^#' | sed 's/^Types:.*/Types: deb-src/' \
      | $SUDO tee /etc/apt/sources.list.d/sharpct-deb-src.sources >/dev/null
  else
    grep -h '^deb ' /etc/apt/sources.list | head -1 | sed 's/^deb /deb-src /' \
      | $SUDO tee /etc/apt/sources.list.d/sharpct-deb-src.list >/dev/null
  fi
  $SUDO apt-get update -qq
  apt-get source --download-only "$package=$version" >/dev/null
fi
command -v dpkg-source >/dev/null || $SUDO apt-get install -y -qq --no-install-recommends dpkg-dev >/dev/null
dpkg-source -x --no-check ./*.dsc src >/dev/null
cmake -S src -B build -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo -DTBB_SANITIZE=thread \
  -DTBB_TEST=OFF -DTBB_EXAMPLES=OFF -DTBB_STRICT=OFF -DTBBMALLOC_BUILD=OFF \
  -DTBB_DISABLE_HWLOC_AUTOMATIC_SEARCH=ON -DCMAKE_INSTALL_PREFIX="$prefix" >/dev/null
cmake --build build -j "$(nproc)" >/dev/null
cmake --install build >/dev/null
echo "$prefix"
