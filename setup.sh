#!/usr/bin/env bash
# Set up on a fresh Debian machine and run the main job on the embedded sample.
set -euo pipefail
cd "$(dirname "$0")"
# Debian's gmsh (the mesher) and libhdf5-dev (the bundle's HDF5 heavy data)
if ! command -v gmsh > /dev/null || ! pkg-config --exists hdf5 2> /dev/null; then
  SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends gmsh libhdf5-dev pkg-config > /dev/null
fi
cargo build --release
./target/release/pipeline make samples/colon_short.stl --out colon_short.case "$@"
./target/release/pipeline check colon_short.case
