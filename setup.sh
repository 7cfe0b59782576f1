#!/usr/bin/env bash
# Set up on a fresh Debian machine and run the main job on the embedded sample.
set -euo pipefail
cd "$(dirname "$0")"
if ! command -v gmsh > /dev/null; then
  SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq gmsh > /dev/null
fi
cargo build --release
./target/release/pipeline make samples/colon_short.stl --out colon_short.case "$@"
./target/release/pipeline check colon_short.case
