#!/usr/bin/env bash
# End-to-end timings of `pipeline make` on large generated tubes (not a test).
# Usage: pipeline/benches/bench.sh   (builds the release binary first)
set -euo pipefail
root=$(cd "$(dirname "$0")/../.." && pwd)
cargo build --release --manifest-path "$root/Cargo.toml" -q
P="$root/target/release/pipeline"
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
cd "$work"
stage_secs() { python3 -c "import json,sys; d=json.load(sys.stdin); print(' '.join(f\"{s['name']}={s['seconds']:.3f}s{'(cached)' if s['cached'] else ''}\" for s in d['stages']))"; }

"$P" -q sample colon --edge 0.0301 --open --out big.stl
echo "2 M-triangle binary STL: $(du -h big.stl | cut -f1)"
/usr/bin/time -f "  make (first run): %e s wall, %M KB max RSS" "$P" -q make big.stl --out big.case --until repair --json | stage_secs
/usr/bin/time -f "  make (cached rerun): %e s wall" "$P" -q make big.stl --out big.case --until repair --json | stage_secs

"$P" -q sample colon --edge 0.0602 --noise 0.005 --out noisy.stl
echo "500 k-triangle noisy tube:"
/usr/bin/time -f "  make: %e s wall, %M KB max RSS" "$P" -q make noisy.stl --out noisy.case --until repair --json | stage_secs
for i in 1 2 3; do
  /usr/bin/time -f "  cached rerun $i: %e s wall" "$P" -q make noisy.stl --out noisy.case --until repair --json > /dev/null
done

echo "colon-healthy (template geometry, default mesh), every stage:"
/usr/bin/time -f "  make: %e s wall, %M KB max RSS" "$P" -q make --template colon-healthy --out colon.case --json | stage_secs
python3 - colon.case <<'PY'
import json, sys, glob
case = sys.argv[1]
v = json.load(open(glob.glob(case + "/.cache/volume/*/volume_report.json")[0]))
q = v["quality"]
print(f"  gmsh {v['gmsh_seconds']:.2f} s for {q['tets']} tets ({q['nodes']} nodes), min/mean radius ratio {q['min_radius_ratio']:.3f}/{q['mean_radius_ratio']:.3f}")
PY
