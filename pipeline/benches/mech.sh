#!/usr/bin/env bash
# Mechanics and electromechanics benchmark and experiments (not a test):
# 1. colon-healthy's default mesh: the EP to 600 s (checkpointed), then
#    coupled steps 600 → 601 s: seconds per coupled step (assembly,
#    factorisation, solves, EP), Newton and GMRES iterations, max RSS;
# 2. colon-healthy, coarse: 600 → 612 s from the entrained state with and
#    without the serosa's springs: max |u|, p_i and p ranges, Newton;
# 3. colon-patch with μ_p = μ_t/2, μ_t, 2μ_t: p and p_i inside and outside
#    the patch at the same instant;
# 4. hernia-severe and adhesion: 5 s each, displacement by region.
# Usage: pipeline/benches/mech.sh [--quick]   (--quick: parts 2–4 only)
set -euo pipefail
root=$(cd "$(dirname "$0")/../.." && pwd)
cargo build --release --manifest-path "$root/Cargo.toml" -q
P="${PIPELINE:-$root/target/release/pipeline}"
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
cd "$work"
py=/usr/bin/python3
report() {
  "$py" - "$1" <<'PY'
import json, sys
s = json.load(open(sys.argv[1] + "/summary.json"))
n = s["newton"]
sec = s.get("seconds_per_coupled_step", {})
print(f"  {s['nodes']} nodes, {s['cells']} tets, {s['unknowns']} unknowns, L nnz {s.get('factor_nonzeros')}")
print(f"  Newton {n['iterations_mean']:.2f} per step (max {n['iterations_max']}), GMRES {n['krylov_iterations_mean']:.1f} per correction, "
      f"{n['factorisations']} factorisations in {s.get('mechanics_solves', s.get('load_steps'))} solves")
if sec:
    tot = sum(sec.values())
    print("  s per coupled step: " + ", ".join(f"{k} {v:.3f}" for k, v in sec.items()) + f"; total {tot:.3f}")
print(f"  max |u| {s['max_displacement_cm']:.3f} cm, J {s['J_range'][0]:.3f}…{s['J_range'][1]:.3f}")
for k in ("p_i_range_by_region_kpa", "p_range_by_region_kpa", "displacement_by_region_cm"):
    if k in s:
        print(f"  {k}: " + json.dumps(s[k], separators=(",", ":")))
PY
}
ep_to() {  # case, t
  "$P" -q solve "$1" --t-end "$2" --checkpoint-every "$2" --no-frames
}
if [ "${1:-}" != "--quick" ]; then
  echo "1. colon-healthy default mesh, coupled steps 600 → 601 s:"
  "$P" -q make --template colon-healthy --out colon.case
  ep_to colon.case 600
  /usr/bin/time -f "  %e s wall, %M KB max RSS" \
    "$P" -q solve colon.case --physics em --from colon.case/results/ep --t-start 600 --t-end 601 --no-frames
  report colon.case/results/em
fi
echo "2. colon-healthy, edge 0.6, 600 → 612 s:"
"$P" -q make --template colon-healthy --out c.case --set geometry.edge=0.6
ep_to c.case 600
for springs in "" "--no-springs"; do
  echo " ${springs:-with springs}:"
  "$P" -q solve c.case --physics em --from c.case/results/ep --t-start 600 --t-end 612 --no-frames $springs --results "em$springs"
  report "em$springs"
done
echo "3. colon-patch, edge 0.6, μ_p/μ_t = 0.5, 1, 2, 600 → 606 s:"
for mu in 0.5 1 2; do
  "$P" -q make --template colon-patch --out "patch$mu.case" --set geometry.edge=0.6 --set patch.mu_scale=$mu
  ep_to "patch$mu.case" 600
  "$P" -q solve "patch$mu.case" --physics em --from "patch$mu.case/results/ep" --t-start 600 --t-end 606 --no-frames
  echo " μ_p = $mu μ_t:"
  report "patch$mu.case/results/em"
done
for t in hernia-severe adhesion; do
  echo "4. $t, 5 s from rest-free start at 300 s:"
  "$P" -q make --template $t --out "$t.case"
  ep_to "$t.case" 300
  "$P" -q solve "$t.case" --physics em --from "$t.case/results/ep" --t-start 300 --t-end 305 --no-frames
  report "$t.case/results/em"
done
