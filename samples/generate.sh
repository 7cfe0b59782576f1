#!/usr/bin/env bash
# Regenerate the committed sample surfaces with the tool's own generator.
# Usage: samples/generate.sh [path/to/pipeline]
set -euo pipefail
cd "$(dirname "$0")"
P=${1:-../target/release/pipeline}
# short capped colon, binary STL, cm: the README's sample and the tests' workhorse
"$P" sample colon --length 10 --edge 0.5 --out colon_short.stl
# the same tube in millimetres, ASCII, painted in three groups
"$P" sample colon --length 10 --edge 0.5 --units mm --bands 3 --ascii --out colon_short_mm_groups.stl
# open c-loop with vertex noise
"$P" sample c-loop --open --edge 0.3 --noise 0.02 --seed 2 --out c_loop_open_noisy.stl
# capped u-loop, limbs 1 cm apart
"$P" sample u-loop --edge 0.3 --out u_loop.stl
# helix as VTK XML PolyData
"$P" sample helix --edge 0.3 --out helix.vtp
