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
/usr/bin/time -f "  make (first run): %e s wall, %M KB max RSS" "$P" -q make big.stl --out big.case --json | stage_secs
/usr/bin/time -f "  make (cached rerun): %e s wall" "$P" -q make big.stl --out big.case --json | stage_secs

"$P" -q sample colon --edge 0.0602 --noise 0.005 --out noisy.stl
echo "500 k-triangle noisy tube:"
/usr/bin/time -f "  make: %e s wall, %M KB max RSS" "$P" -q make noisy.stl --out noisy.case --json | stage_secs
for i in 1 2 3; do
  /usr/bin/time -f "  cached rerun $i: %e s wall" "$P" -q make noisy.stl --out noisy.case --json > /dev/null
done
