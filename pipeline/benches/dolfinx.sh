#!/usr/bin/env bash
# dolfinx beside ours (not a test): the exported solve_ep.py on 1 and 2 MPI
# ranks and `pipeline solve` on the same bundle, 100 s of EP each, on
# colon-healthy's default mesh (31.6 k nodes; 20 s on a finer one,
# geometry.edge=0.17, about 111 k nodes); ms per step, the CG iterations,
# and `pipeline compare` of the two solvers (largest frequency, arrival and
# u_s differences).
#
# Usage: pipeline/benches/dolfinx.sh [--quick]   (--quick: the default mesh only)
# Needs python3-dolfinx, python3-h5py and mpirun (openmpi-bin).
set -euo pipefail
root=$(cd "$(dirname "$0")/../.." && pwd)
cargo build --release --manifest-path "$root/Cargo.toml" -q
P="${PIPELINE:-$root/target/release/pipeline}"
py=/usr/bin/python3
export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
cd "$work"
edges=("")
[ "${1:-}" != "--quick" ] && edges=("" "0.17")
for edge in "${edges[@]}"; do
  t_end=100
  [ -n "$edge" ] && t_end=20   # the fine mesh: 200 steps are enough for ms per step
  name=colon${edge:+_$edge}
  sets=()
  [ -n "$edge" ] && sets=(--set "geometry.edge=$edge")
  "$P" make -q --template colon-healthy --out "$name.case" "${sets[@]}"
  "$P" export dolfinx "$name.case" > /dev/null 2>&1
  "$P" solve -q "$name.case" --t-end "$t_end" --no-frames
  ours=$("$py" -c "import json,sys; s=json.load(open(sys.argv[1])); print(f\"{1e3*s['wall_seconds']/s['steps']:.2f} {s['nodes']}\")" "$name.case/results/ep/summary.json")
  echo "$name: $(echo "$ours" | cut -d' ' -f2) nodes"
  echo "  ours (pipeline solve, 2 threads): $(echo "$ours" | cut -d' ' -f1) ms per step (wall / steps)"
  for n in 1 2; do
    /usr/bin/time -f "%M" -o "rss_$n" mpirun -n "$n" "$py" "$name.dolfinx/solve_ep.py" --t-end "$t_end" --frames-every 0 \
      --out "$name.dolfinx/results/ep_n$n" > /dev/null 2> "log_$n" || { cat "log_$n"; exit 1; }
    "$py" - "$name.dolfinx/results/ep_n$n/summary.json" "$n" "$(cat "rss_$n")" <<'PY'
import json, sys
s = json.load(open(sys.argv[1]))
it = s["cg_iterations_per_step"]
print(f"  dolfinx -n {sys.argv[2]}: {1e3 * s['seconds_per_step']:.2f} ms per step "
      f"(CG {it['smc']:.1f} + {it['icc']:.1f} iterations; setup {s['setup_seconds']:.1f} s; "
      f"mpirun's max RSS {int(sys.argv[3]) / 1024:.0f} MB)")
PY
  done
  "$P" compare "$name.case/results/ep" "$name.dolfinx/results/ep_n2" | tail -2 | sed 's/^/  /'
done
