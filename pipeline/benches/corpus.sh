#!/usr/bin/env bash
# Yield of `pipeline make` on a folder of real segmented surfaces (not a test).
#
# Usage: pipeline/benches/corpus.sh [DIR] [-- MAKE-ARGS...]
#   DIR        folder searched recursively for surfaces (.vtk .vtp .stl .obj .ply .off);
#              default ../shared/data/corpus beside the repository
#   MAKE-ARGS  passed to every `pipeline make` (e.g. -- --set volume.threads=1)
#   KEEP=DIR   keep the cases in DIR instead of a temporary folder
#   ONLY=REGEX run only the surfaces whose path matches REGEX
#   PIPELINE=BIN use this binary instead of building the release one
#
# One row per surface: exit status, seconds, the stage that stopped it (or `bundle` when the
# bundle was built and `pipeline check` accepted it), the units ingest chose, tets, minimum
# radius ratio, the
# centreline's mean distance to the organ's path divided by the median centreline radius, and
# (with numpy and VTK's Python bindings, see centred.py) how far our centreline and the path each
# lie from the lumen's section centres, over the median radius.
# The organ's path is the `*path*.jsn`/`*path*.csv` file in the surface's folder (coordinates of
# the surface file) nearest to our centreline, clipped between the path points nearest the
# centreline's two ends. Last column: how much of its segment the case covers, by the authors'
# data (`segment_coverage.py` in the tools folder beside the corpus, or COVERAGE_PY=...; numpy);
# then the fractions of the input's area and length the case keeps, by its own measure
# (`input.kept` in case.json).
# The last rows give the yield.
set -uo pipefail
root=$(cd "$(dirname "$0")/../.." && pwd)
dir=${1:-$root/../shared/data/corpus}
[ $# -gt 0 ] && shift
[ "${1:-}" = "--" ] && shift
extra=("$@")
[ -d "$dir" ] || { echo "corpus.sh: no folder $dir" >&2; exit 2; }
if [ -n "${PIPELINE:-}" ]; then P=$PIPELINE; else
  cargo build --release --manifest-path "$root/Cargo.toml" -q -p gut-pipeline || exit 1
  P="$root/target/release/pipeline"; fi
if [ -n "${KEEP:-}" ]; then work=$KEEP; mkdir -p "$work"; else
  work=$(mktemp -d); trap 'rm -rf "$work"' EXIT; fi

rows="$work/rows.tsv"
: > "$rows"
n=0
while IFS= read -r f; do
  if [ -n "${ONLY:-}" ] && ! [[ "$f" =~ $ONLY ]]; then continue; fi
  n=$((n + 1))
  case_dir="$work/case$n"
  rm -rf "$case_dir"
  t0=$(date +%s.%N)
  "$P" make "$f" --out "$case_dir" --json "${extra[@]}" > "$work/out$n.json" 2> "$work/err$n.txt"
  rc=$?
  t1=$(date +%s.%N)
  check_rc=-
  if [ $rc -eq 0 ]; then
    "$P" -q check "$case_dir" > /dev/null 2>> "$work/err$n.txt"
    check_rc=$?
  fi
  BENCHES="$root/pipeline/benches" COVERAGE_PY="${COVERAGE_PY:-$dir/../../tools/segment_coverage.py}" python3 - "$f" "$case_dir" "$rc" "$check_rc" "$t0" "$t1" "$work/err$n.txt" "$P" >> "$rows" <<'PY'
import glob, json, math, os, subprocess, sys
f, case, rc, check_rc, t0, t1, errf, P = sys.argv[1:9]
rc = int(rc)
secs = float(t1) - float(t0)
err = open(errf, errors="replace").read().strip().splitlines()
msg = next((l for l in reversed(err) if l.startswith("error")), err[-1] if err else "")
stop = "-"
if os.path.isdir(case):
    try:
        st = json.loads(subprocess.run([P, "-q", "status", case, "--json"], capture_output=True,
                                       text=True).stdout)
        stop = next((s["name"] for s in st["stages"] if s.get("state") != "fresh"), "bundle")
    except Exception:
        stop = "?"
else:
    stop = "ingest"
if rc == 0 and check_rc != "0":
    stop = "check"
tets = rr = rel = ours_off = path_off = "-"
BENCHES = os.environ["BENCHES"]
def rd(p):
    try:
        return json.load(open(p))
    except Exception:
        return None
vol = rd(os.path.join(case, "stages", "volume", "volume_report.json"))
if vol:
    q = vol.get("quality", {})
    tets, rr = q.get("tets", "-"), q.get("min_radius_ratio", "-")
    if isinstance(rr, float):
        rr = f"{rr:.2g}"
ing = rd(os.path.join(case, "stages", "ingest", "ingest_report.json"))
cl = os.path.join(case, "stages", "centreline", "centreline.csv")
if rc == 0 and ing and os.path.exists(cl):
    to_cm = {"mm": 0.1, "cm": 1.0, "m": 100.0}[ing["units"]]
    lines = open(cl).read().split("\n")
    head = lines[0].split(",")
    ri = head.index("radius")
    rows = [list(map(float, l.split(","))) for l in lines[1:] if l.strip()]
    ours = [r[:3] for r in rows]
    radii = sorted(r[ri] for r in rows)
    med = radii[len(radii) // 2]
    def load(p):
        if p.endswith(".csv"):
            return [[float(x) * to_cm for x in l.split(",")[:3]]
                    for l in open(p).read().split("\n")[1:] if l.strip()]
        return [[x * to_cm for x in q] for q in json.load(open(p))["points"]]
    def d2(a, b):
        return (a[0] - b[0]) ** 2 + (a[1] - b[1]) ** 2 + (a[2] - b[2]) ** 2
    def seg(p, a, b):
        ab = [b[i] - a[i] for i in range(3)]
        l = sum(x * x for x in ab)
        t = 0.0 if l == 0 else max(0.0, min(1.0, sum(ab[i] * (p[i] - a[i]) for i in range(3)) / l))
        return math.sqrt(d2(p, [a[i] + t * ab[i] for i in range(3)]))
    best = None
    folder = os.path.dirname(f)
    for pf in sorted(glob.glob(os.path.join(folder, "*path*.jsn")) + glob.glob(os.path.join(folder, "*path*.csv"))):
        ref = load(pf)
        i0 = min(range(len(ref)), key=lambda i: d2(ref[i], ours[0]))
        i1 = min(range(len(ref)), key=lambda i: d2(ref[i], ours[-1]))
        clip = ref[min(i0, i1):max(i0, i1) + 1]
        if len(clip) < 2:
            continue
        mean = sum(min(seg(p, clip[j], clip[j + 1]) for j in range(len(clip) - 1)) for p in ours) / len(ours)
        if best is None or mean < best[0]:
            best = (mean, pf)
    if best:
        rel = f"{best[0] / med:.3f}"
        surf = os.path.join(case, "stages", "open", "surface.vtp")
        py = os.environ.get("CENTRED_PYTHON") or (
            "/usr/bin/python3" if os.path.exists("/usr/bin/python3") else "python3")
        try:
            out = subprocess.run([py, os.path.join(BENCHES, "centred.py"),
                                  surf, cl, best[1], str(to_cm)],
                                 capture_output=True, text=True, timeout=600).stdout.split()
            if len(out) == 2:
                ours_off, path_off = out
        except Exception:
            pass
# how much of its segment the case covers, by the authors' data (segment_coverage.py beside the
# corpus, with numpy): our centreline's stretch of the organ's path over the segment's
cover = "-"
cov_py = os.environ.get("COVERAGE_PY", "")
if rc == 0 and os.path.exists(cl) and os.path.exists(cov_py):
    py = os.environ.get("CENTRED_PYTHON") or (
        "/usr/bin/python3" if os.path.exists("/usr/bin/python3") else "python3")
    try:
        c = json.loads(subprocess.run([py, cov_py, f, cl], capture_output=True, text=True,
                                      timeout=600).stdout).get("coverage")
        if c is not None:
            cover = f"{c:.2f}"
    except Exception:
        pass
# how much of the input the case keeps, by its own measure (case.json input.kept)
kept = "-"
man = rd(os.path.join(case, "bundle", "case.json"))
if man and man.get("input", {}).get("kept"):
    k = man["input"]["kept"]
    kept = f"{k['area_fraction']:.2f}/{k['length_fraction']:.2f}"
name = os.path.relpath(f, os.path.dirname(os.path.dirname(f)))
msg = msg.replace("\t", " ")
if len(msg) > 160:
    msg = msg[:157] + "..."
units = ing["units"] if ing else "-"
print("\t".join(map(str, [name, rc, f"{secs:.1f}", stop, units, tets, rr, rel, ours_off, path_off, msg if rc != 0 or check_rc != "0" else "", cover, kept])))
PY
  tail -n 1 "$rows" >&2
done < <(find "$dir" -type f \( -iname '*.vtk' -o -iname '*.vtp' -o -iname '*.stl' -o -iname '*.obj' -o -iname '*.ply' -o -iname '*.off' \) | sort)

python3 - "$rows" <<'PY'
import sys
rows = [l.rstrip("\n").split("\t") for l in open(sys.argv[1]) if l.strip()]
hdr = ["surface", "exit", "s", "stopped at", "units", "tets", "min rr", "dist/r",
       "off-centre/r ours", "off-centre/r path", "message", "coverage", "kept area/length"]
print("| " + " | ".join(hdr) + " |")
print("|" + "|".join("---" for _ in hdr) + "|")
for r in rows:
    print("| " + " | ".join(r[:13]) + " |")
def num(x):
    try:
        return float(x)
    except ValueError:
        return None
built = [r for r in rows if r[3] == "bundle"]
close = [r for r in built if num(r[7]) is not None and num(r[7]) <= 0.25]
# a case off its path where the path, not ours, is off the lumen's section centres
off_path = [r for r in built if r not in close and None not in (num(r[8]), num(r[9]))
            and num(r[9]) > 0.25 and num(r[8]) < num(r[9])]
panics = sum(1 for r in rows if r[1] == "101")
ones = sum(1 for r in rows if r[1] == "1")
covered = [r for r in built if len(r) > 11 and num(r[11]) is not None]
short = [r for r in covered if num(r[11]) < 2 / 3]
print()
if covered:
    print(f"coverage (the authors' stretch of the path our centreline spans): measured on {len(covered)} built cases; "
          f"{len(short)} cover less than two thirds" + (": " + ", ".join(f"{r[0]} ({r[11]})" for r in short) if short else ""))
print(f"yield: {len(built)} of {len(rows)} built a bundle that `pipeline check` accepts; "
      f"{len(close)} of them within 0.25 median radii of the path; exit 1: {ones}; panics: {panics}")
if off_path:
    print(f"of the others, {len(off_path)} have a reference path that runs more than 0.25 median radii "
          f"off the lumen's section centres, farther than our centreline: "
          + ", ".join(f"{r[0]} (path {r[9]}, ours {r[8]})" for r in off_path))
PY
