#!/usr/bin/env bash
# Electrophysiology benchmark and convergence study (not a test):
# 1. conduction velocity (the same wave tracked at two interior probes) on
#    colon-healthy at three mesh refinements (about 9 k, 31.6 k and 80 k
#    nodes), 600 s each, with the
#    consistent and the lumped mass matrix; ms per step at each size and
#    the exponent of its growth with the node count;
# 2. the full 1000 s run at Δt = 0.1 on colon-healthy's default mesh:
#    wall time, max RSS, the split between solves and reaction updates;
# 3. side by side on that bundle, 100 s each, in this one run: ours with
#    the single- and the double-precision factor, and, when python3-dolfin
#    is installed, the legacy-FEniCS reference (ep_fenics.py: the same
#    weak form and time stepping) with MUMPS reused and with CG + AMG;
#    ms per step, the ratios, and the largest difference of the probes.
#
# Measured on the 2-core machine (min of the runs below, ms per step):
#
# | variant (colon-healthy, 31.6 k nodes)                          | ms/step |
# |----------------------------------------------------------------|---------|
# | Cholesky f64, direct (before)                                   | 5.3–8.3 |
# | Jacobi-CG from u*, tol 1e-8 (50 + 15 iterations)                | 52      |
# | Jacobi-CG from u*, tol 1e-10 (56 + 29 iterations)               | 62      |
# | Cholesky f32 of the correction, residual −Δt D K u* in f64      | 4.1     |
# | the same, faer's parallel solve in place of one solve per core  | slower  |
# | the same, our one-column supernodal solve (SSE2)                | 3.5–3.7 |
# | the same, compiled for AVX2 as well (picked at run time)        | 3.0–3.1 |
# | the same, also AVX-512                                          | 3.1–3.3 |
# | the same, u32 row indices of the supernodes                     | 3.0–3.4 |
# | the same, the factor packed (each diagonal block's strict lower  | 2.4–2.6 |
# |   triangle only) and its rows below 1e-8 of their own size dropped |       |
# | the same, rows below 1e-7 dropped (1e-6)                        | 2.4–2.6 (2.4–2.5) |
# | the same, K with u32 indices for the residual                   | 2.5–2.6 |
# (rows 4–7 interleaved with faer's solve at 3.8–4.8 ms in the same
# runs, the last four with the AVX2 solve at 2.9–3.0; AVX-512, u32 indices
# and K's u32 indices gained nothing and were dropped, and so was a drop
# tolerance above 1e-8: the probes' largest difference from the double
# solve over 100 s is 3.3e-8 without dropping, 3.4e-8 at 1e-8, 3.5e-8 at
# 1e-7 and 1.2e-7 at 1e-6, of a range of 1.56)
#
# The two triangular solves are the step: nnz(L) = 3.25e6 per layer (AMD,
# 103 per row: the tube's cross-section is the separator), read twice per
# solve. faer stores each supernode's diagonal block as a full square (the
# upper halves are 0.39e6 of those values), and the factor decays away
# from the diagonal: packed, with the rows below 1e-8 of their own size
# dropped, 2.37e6 values remain for the SMC layer and 2.11e6 for the ICC. A geometric nested dissection (recursive bisection along each
# part's principal axis, cutting the rings as well) gave 3.17–3.71e6 by its
# leaf size: within 2 % of AMD at best, so AMD stays. The single factor halves the bytes; its error, applied to the
# correction alone, is 5e-7 of the range of u_s at worst over 700 s on the
# coarse colon (the unit test bounds it by 1e-6 over 100 s on a tube).
#
# Usage: pipeline/benches/ep.sh [--quick]   (--quick: parts 2 and 3 only)
set -euo pipefail
root=$(cd "$(dirname "$0")/../.." && pwd)
cargo build --release --manifest-path "$root/Cargo.toml" -q
P="${PIPELINE:-$root/target/release/pipeline}"
py=/usr/bin/python3
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
cd "$work"
report() {
  "$py" - "$1" <<'PY'
import json, sys
s = json.load(open(sys.argv[1] + "/summary.json"))
ms = 1e3 * (s['solve_seconds'] + s['reaction_seconds']) / s['steps']
print(f"  {s['nodes']} nodes, {s['cells']} tets: CV {s['cv_cm_per_s']:.3f} cm/s over {s['cv_distance_cm']:.2f} cm, "
      f"frequency {s['frequency_cpm']:.3f} cpm (proximal intrinsic {s['proximal_intrinsic_cpm']:.3f}), "
      f"entrained at {s['entrainment']['spread_1_percent']['entrained_at_s']} s (1 %), "
      f"{s['entrainment']['spread_0.1_percent']['entrained_at_s']} s (0.1 %); "
      f"{s['steps']} steps in {s['wall_seconds']:.1f} s: {ms:.2f} ms per step "
      f"(solves {s['solve_seconds']:.1f} s, reaction {s['reaction_seconds']:.1f} s, "
      f"factorisation {s['setup_seconds']:.2f} s)")
PY
}
ms_per_step() {
  "$py" -c "import json,sys; s=json.load(open(sys.argv[1]+'/summary.json')); print(1e3*(s['solve_seconds']+s['reaction_seconds'])/s['steps'], s['nodes'])" "$1"
}
if [ "${1:-}" != "--quick" ]; then
  : > sizes.txt
  # 9.1 k, 31.6 k (the default) and, by the measured growth (edge 0.15 gave
  # 111 k nodes), about 80 k nodes
  for edge in 0.45 0.25 0.17; do
    "$P" -q make --template colon-healthy --out "c$edge.case" --set "geometry.edge=$edge"
    for mass in consistent lumped; do
      echo "1. colon-healthy, edge $edge cm, 600 s, $mass mass:"
      "$P" -q solve "c$edge.case" --t-end 600 --no-frames --mass $mass --results "c$edge.$mass"
      report "c$edge.$mass"
    done
    ms_per_step "c$edge.consistent" >> sizes.txt
  done
  "$py" - <<'PY'
import numpy as np
ms, n = np.loadtxt("sizes.txt", unpack=True)
k = np.polyfit(np.log(n), np.log(ms), 1)[0]
print("  ms per step by nodes: " + ", ".join(f"{int(a)}: {b:.2f}" for a, b in zip(n, ms))
      + f"; growth as nodes^{k:.2f}")
PY
fi
echo "2. colon-healthy, default mesh, 1000 s at dt 0.1 (no frames):"
"$P" -q make --template colon-healthy --out colon.case
/usr/bin/time -f "  %e s wall, %M KB max RSS" "$P" -q solve colon.case --t-end 1000 --dt 0.1 --no-frames
report colon.case/results/ep
echo "3. side by side on the default bundle, 100 s:"
for f in single double; do
  "$P" -q solve colon.case --t-end 100 --no-frames --factor $f --results "ours.$f"
  echo "  ours, $f factor: $(ms_per_step ours.$f | cut -d' ' -f1) ms per step"
done
if "$py" -c "import dolfin" 2>/dev/null; then
  for m in lu cg; do
    "$py" "$root/pipeline/benches/ep_fenics.py" colon.case/bundle 100 "fenics.$m" $m > /dev/null 2>&1
  done
  "$py" - <<'PY'
import json
import numpy as np
def ours(name):
    s = json.load(open(f"ours.{name}/summary.json"))
    return 1e3 * (s["solve_seconds"] + s["reaction_seconds"]) / s["steps"]
best = ours("single")
for m, label in (("lu", "MUMPS LU reused"), ("cg", "CG + hypre AMG")):
    t = json.load(open(f"fenics.{m}/timing.json"))
    print(f"  legacy FEniCS, {label}: {t['ms_per_step_mean']:.2f} ms per step "
          f"(least 10-step mean {t['ms_per_step_min_of_10']:.2f}): {t['ms_per_step_mean'] / best:.1f}× ours")
a = np.loadtxt("ours.double/probes.csv", delimiter=",", skiprows=1)
s = np.loadtxt("ours.single/probes.csv", delimiter=",", skiprows=1)
b = np.loadtxt("fenics.lu/probes.csv", delimiter=",", skiprows=1)
row = {round(t, 6): i for i, t in enumerate(a[:, 0])}
i = [row[round(t, 6)] for t in b[:, 0]]
print(f"  largest probe difference over 100 s: FEniCS vs ours (double) {np.abs(a[i, 1:] - b[:, 1:]).max():.2e}, "
      f"ours single vs double {np.abs(a[:, 1:] - s[:, 1:]).max():.2e}")
PY
else
  echo "  (python3-dolfin is not installed: no FEniCS comparison)"
fi
