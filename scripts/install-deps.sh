#!/usr/bin/env bash
# Installs the Debian 12 packages sharpct builds, tests and runs with (skips what is present).
set -euo pipefail
packages=(
  cmake ninja-build g++ pkg-config
  libtbb-dev libeigen3-dev libhdf5-dev libboost-program-options-dev zlib1g-dev
  nlohmann-json3-dev libgtest-dev libbenchmark-dev libtiff-dev
  python3 python3-dev python3-numpy python3-h5py python3-vtk9 python3-pytest python3-matplotlib
  pybind11-dev time
  libopenmpi-dev openmpi-bin
)
missing=()
for p in "${packages[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -eq 0 ]; then
  exit 0
fi
echo "sharpct: installing ${missing[*]}" >&2
SUDO=""
[ "$(id -u)" -eq 0 ] || SUDO="sudo"
export DEBIAN_FRONTEND=noninteractive
$SUDO apt-get update -qq
$SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
