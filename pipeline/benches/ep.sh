#!/usr/bin/env bash
# Electrophysiology benchmark and convergence study (not a test):
# - conduction velocity (threshold crossings of u_s at two interior probes)
#   on colon-healthy at three mesh refinements, 600 s each, with the
#   consistent and the lumped mass matrix;
# - the full 1000 s run at Δt = 0.1 on colon-healthy's default mesh:
#   steps/s, wall time, the split between solves and reaction updates.
# Usage: pipeline/benches/ep.sh   (builds the release binary first)
set -euo pipefail
root=$(cd "$(dirname "$0")/../.." && pwd)
cargo build --release --manifest-path "$root/Cargo.toml" -q
P="$root/target/release/pipeline"
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
cd "$work"
report() {
  python3 - "$1" <<'PY'
import json, sys
s = json.load(open(sys.argv[1] + "/summary.json"))
print(f"  {s['nodes']} nodes, {s['cells']} tets: CV {s['cv_cm_per_s']:.3f} cm/s (probes {s['cv_probes']}), "
      f"frequency {s['frequency_cpm']:.3f} cpm (proximal intrinsic {s['proximal_intrinsic_cpm']:.3f}), "
      f"entrained at {s['entrained_at_s']} s; {s['steps']} steps in {s['wall_seconds']:.1f} s = "
      f"{s['steps_per_second']:.0f} steps/s (solves {s['solve_seconds']:.1f} s, reaction {s['reaction_seconds']:.1f} s, "
      f"factorisation {s['setup_seconds']:.2f} s)")
PY
}
for edge in 0.8 0.5 0.3; do
  "$P" -q make --template colon-healthy --out "c$edge.case" --set "geometry.edge=$edge"
  for mass in consistent lumped; do
    echo "colon-healthy, edge $edge cm, 600 s, $mass mass:"
    "$P" -q solve "c$edge.case" --t-end 600 --no-frames --mass $mass --results "c$edge.$mass"
    report "c$edge.$mass"
  done
done
echo "colon-healthy, default mesh, 1000 s at dt 0.1 (no frames):"
"$P" -q make --template colon-healthy --out colon.case
/usr/bin/time -f "  %e s wall, %M KB max RSS" "$P" -q solve colon.case --t-end 1000 --dt 0.1 --no-frames
report colon.case/results/ep
