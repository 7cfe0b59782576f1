#!/usr/bin/env bash
# The physics column of the corpus bench (not a test): the solver on every case a
# `corpus.sh` run built and kept.
#
# Usage: KEEP=dir pipeline/benches/corpus.sh; pipeline/benches/physics.sh dir
#   MAX_TETS=N    skip the cases with more tetrahedra than this (default 60000), so that the
#                 whole run stays within the hour on a small machine
#   EP_END=S      electrophysiology to this time, checkpointed there (default 120 s)
#   EM_SPAN=S     then electromechanics from that checkpoint for this long (default 2 s)
#   PRESSURE=KPA  passive inflation to this luminal pressure (default 1 kPa)
#   ONLY=REGEX    run only the cases whose surface path (rows.tsv) matches REGEX
#   PIPELINE=BIN  use this binary instead of building the release one
#   OUT=FILE      write the table there instead of DIR/physics.tsv (a second run with ONLY
#                 then keeps the first run's)
#
# Per case: `solve --physics mech --pressure $PRESSURE`, `solve --t-end $EP_END
# --checkpoint-every $EP_END`, and `solve --physics em --from … --t-start $EP_END` for
# $EM_SPAN s. For each solve: the exit status (ok when 0), Newton iterations per step, the
# 1st-99th percentiles of J (det F) over the cells (em: the extremes of those over time), max |u| in cm, and, for em, seconds per coupled step. The
# last lines give how many built cases complete each physics, and how many keep J in 0.9–1.1.
set -uo pipefail
root=$(cd "$(dirname "$0")/../.." && pwd)
work=${1:?usage: physics.sh DIR (a KEEP folder of corpus.sh)}
[ -f "$work/rows.tsv" ] || { echo "physics.sh: no $work/rows.tsv (run corpus.sh with KEEP=$work first)" >&2; exit 2; }
if [ -n "${PIPELINE:-}" ]; then P=$PIPELINE; else
  cargo build --release --manifest-path "$root/Cargo.toml" -q -p gut-pipeline || exit 1
  P="$root/target/release/pipeline"; fi
max_tets=${MAX_TETS:-60000}
ep_end=${EP_END:-120}
em_span=${EM_SPAN:-2}
pressure=${PRESSURE:-1}
out=${OUT:-$work/physics.tsv}
: > "$out"
n=0
while IFS=$'\t' read -r name rc secs stop units tets rest; do
  n=$((n + 1))
  case_dir="$work/case$n"
  [ "$stop" = "bundle" ] || continue
  if [ -n "${ONLY:-}" ] && ! [[ "$name" =~ $ONLY ]]; then continue; fi
  if [ "$tets" != "-" ] && [ "$tets" -gt "$max_tets" ]; then
    printf '%s\t%s\tskipped (more than %s tets)\n' "$name" "$tets" "$max_tets" >> "$out"
    tail -n 1 "$out" >&2
    continue
  fi
  rm -rf "$case_dir/results"
  t0=$(date +%s.%N)
  "$P" -q solve "$case_dir" --physics mech --pressure "$pressure" --no-frames \
    --results "$case_dir/results/mech" 2> "$case_dir/mech.err"
  mech_rc=$?
  t1=$(date +%s.%N)
  "$P" -q solve "$case_dir" --t-end "$ep_end" --checkpoint-every "$ep_end" --no-frames \
    --results "$case_dir/results/ep" 2> "$case_dir/ep.err"
  ep_rc=$?
  t2=$(date +%s.%N)
  em_rc=-
  if [ $ep_rc -eq 0 ]; then
    "$P" -q solve "$case_dir" --physics em --from "$case_dir/results/ep" --t-start "$ep_end" \
      --t-end "$(python3 -c "print($ep_end + $em_span)")" --no-frames \
      --results "$case_dir/results/em" 2> "$case_dir/em.err"
    em_rc=$?
  fi
  t3=$(date +%s.%N)
  python3 - "$name" "$tets" "$case_dir" "$mech_rc" "$ep_rc" "$em_rc" "$t0" "$t1" "$t2" "$t3" >> "$out" <<'PY'
import json, os, sys
name, tets, case, mech_rc, ep_rc, em_rc = sys.argv[1:7]
t0, t1, t2, t3 = map(float, sys.argv[7:11])
def summary(physics):
    try:
        return json.load(open(os.path.join(case, "results", physics, "summary.json")))
    except Exception:
        return None
def err(physics):
    try:
        lines = [l for l in open(os.path.join(case, physics + ".err"), errors="replace")
                 if l.startswith("error")]
        m = lines[-1].strip() if lines else ""
        return m[:140] + ("..." if len(m) > 140 else "")
    except Exception:
        return ""
def cols(physics, rc, secs):
    s = summary(physics) if rc == "0" else None
    if rc != "0":
        return [f"exit {rc}" if rc != "-" else "not run", "-", "-", "-", f"{secs:.0f}", err(physics)]
    n = s.get("newton", {})
    # the 1st-99th percentile of J over the cells where the solver gives it, else its range
    j = s.get("J_percentiles_1_99") or s.get("J_range") or ["-", "-"]
    fmt = lambda x: f"{x:.3f}" if isinstance(x, float) else str(x)
    sec = s.get("seconds_per_coupled_step")
    per = f"{sum(sec.values()):.2f}" if isinstance(sec, dict) else f"{secs:.0f}"
    return ["ok", fmt(n.get("iterations_mean", "-")), f"{fmt(j[0])}–{fmt(j[1])}",
            fmt(s.get("max_displacement_cm", "-")), per, ""]
row = [name, tets] + cols("mech", mech_rc, t1 - t0) + [("ok" if ep_rc == "0" else f"exit {ep_rc}"),
                                                      f"{t2 - t1:.0f}"] + cols("em", em_rc, t3 - t2)
print("\t".join(map(str, row)))
PY
  tail -n 1 "$out" >&2
done < "$work/rows.tsv"
python3 - "$out" "$pressure" "$ep_end" "$em_span" <<'PY'
import sys
rows = [l.rstrip("\n").split("\t") for l in open(sys.argv[1]) if l.strip()]
ran = [r for r in rows if len(r) > 3]
def j_ok(lo_hi):
    try:
        lo, hi = map(float, lo_hi.split("–"))
        return 0.9 <= lo and hi <= 1.1
    except Exception:
        return False
mech = sum(r[2] == "ok" for r in ran)
em = sum(r[10] == "ok" for r in ran)
print("case\ttets\tmech\tnewton/step\tJ\tmax|u| cm\ts\terror\tep\ts\tem\tnewton/step\tJ\tmax|u| cm\ts/coupled step\terror")
for r in rows:
    print("\t".join(r))
print(f"physics: {len(ran)} cases run ({len(rows) - len(ran)} skipped by size); "
      f"mech to {sys.argv[2]} kPa completes on {mech}/{len(ran)}, J in 0.9–1.1 on "
      f"{sum(r[2] == 'ok' and j_ok(r[4]) for r in ran)}; em {sys.argv[3]}→{float(sys.argv[3]) + float(sys.argv[4]):g} s "
      f"completes on {em}/{len(ran)}, J in 0.9–1.1 on {sum(r[10] == 'ok' and j_ok(r[12]) for r in ran)}")
PY
