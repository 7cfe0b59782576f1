#!/usr/bin/env python3
"""Mutation campaign of `pipeline make` over the surface formats (not a test).

Usage: pipeline/benches/fuzz.py [--mutants N] [--jobs J] [--seed S] [--limit SECONDS]
                                [--until STAGE] [--pipeline BIN] [--keep DIR]

Seeds are small surfaces written by `pipeline sample` (colon, c-loop, u-loop, helix; open and
capped) in every format ingest reads: binary and ASCII STL, OBJ, ASCII and binary PLY, legacy
VTK, VTP; and the repository's malformed files (tests/data/bad). Each mutant is one seed with
one to three mutations: bit flips, random bytes, a cut, a copied or removed range, a truncated
tail, swapped or repeated lines, and for the text formats a number changed (negated, scaled by
1e-3..1e6, 0, NaN, inf, a huge value: fins, spikes and tiny tubes), a whole file rescaled, or a
header count changed. Every mutant runs `pipeline make MUTANT --out CASE -q` (in parallel, J at
a time) with a hard limit of 2 × SECONDS; a run is *slow* past SECONDS (60 by default).
`--until STAGE` stops each make after that stage (`make --until`): the geometry stages, where
malformed input does its damage, at a fraction of the cost of whole cases.

Prints the distribution of exit statuses, the stages that stopped the runs, the slowest runs,
and every panic (a Rust panic message, status 101, or a signal); each such mutant is kept in
KEEP (default: a folder under /tmp) to reproduce it with the printed command.
"""

import argparse
import collections
import concurrent.futures as cf
import os
import random
import re
import shutil
import signal
import struct
import subprocess
import sys
import tempfile
import time

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", ".."))


def sh(args, **kw):
    return subprocess.run(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, **kw)


def read_stl_ascii(path):
    tris, cur = [], []
    for line in open(path):
        w = line.split()
        if w and w[0] == "vertex":
            cur.append(tuple(float(x) for x in w[1:4]))
            if len(cur) == 3:
                tris.append(cur)
                cur = []
    return tris


def indexed(tris):
    index, verts, faces = {}, [], []
    for t in tris:
        f = []
        for v in t:
            if v not in index:
                index[v] = len(verts)
                verts.append(v)
            f.append(index[v])
        faces.append(f)
    return verts, faces


def write_obj(path, verts, faces):
    with open(path, "w") as f:
        f.write("# seed\n")
        for v in verts:
            f.write("v %.9g %.9g %.9g\n" % v)
        for t in faces:
            f.write("f %d %d %d\n" % tuple(i + 1 for i in t))


def write_ply(path, verts, faces, binary):
    head = (
        "ply\nformat %s 1.0\nelement vertex %d\nproperty float x\nproperty float y\n"
        "property float z\nelement face %d\nproperty list uchar int vertex_indices\nend_header\n"
        % ("binary_little_endian" if binary else "ascii", len(verts), len(faces))
    )
    with open(path, "wb") as f:
        f.write(head.encode())
        if binary:
            for v in verts:
                f.write(struct.pack("<3f", *v))
            for t in faces:
                f.write(struct.pack("<B3i", 3, *t))
        else:
            for v in verts:
                f.write(("%.7g %.7g %.7g\n" % v).encode())
            for t in faces:
                f.write(("3 %d %d %d\n" % tuple(t)).encode())


def write_vtk(path, verts, faces):
    with open(path, "w") as f:
        f.write("# vtk DataFile Version 3.0\nseed\nASCII\nDATASET POLYDATA\n")
        f.write("POINTS %d float\n" % len(verts))
        for v in verts:
            f.write("%.7g %.7g %.7g\n" % v)
        f.write("POLYGONS %d %d\n" % (len(faces), 4 * len(faces)))
        for t in faces:
            f.write("3 %d %d %d\n" % tuple(t))


def make_seeds(pipeline, out):
    seeds = []
    shapes = [
        ("colon", ["--radius", "1", "--length", "4", "--edge", "0.6"]),
        ("colon", ["--radius", "0.4", "--length", "3", "--edge", "0.25", "--open"]),
        ("c-loop", ["--radius", "0.8", "--edge", "0.6"]),
        ("u-loop", ["--radius", "0.6", "--edge", "0.4", "--open"]),
        ("helix", ["--radius", "0.5", "--edge", "0.35"]),
    ]
    for k, (shape, args) in enumerate(shapes):
        stl = os.path.join(out, "seed%d_%s.stl" % (k, shape))
        r = sh([pipeline, "sample", shape, "--ascii", "-q", "--out", stl] + args)
        if r.returncode != 0:
            sys.exit("fuzz.py: `pipeline sample %s` failed: %s" % (shape, r.stderr.decode()))
        seeds.append(stl)
        bin_stl = stl.replace(".stl", "_bin.stl")
        sh([pipeline, "sample", shape, "-q", "--out", bin_stl] + args)
        seeds.append(bin_stl)
        vtp = stl.replace(".stl", ".vtp")
        sh([pipeline, "sample", shape, "-q", "--out", vtp] + args)
        seeds.append(vtp)
        verts, faces = indexed(read_stl_ascii(stl))
        for ext, write in [
            (".obj", lambda p: write_obj(p, verts, faces)),
            (".ply", lambda p: write_ply(p, verts, faces, False)),
            ("_bin.ply", lambda p: write_ply(p, verts, faces, True)),
            (".vtk", lambda p: write_vtk(p, verts, faces)),
        ]:
            p = stl.replace(".stl", ext)
            write(p)
            seeds.append(p)
    bad = os.path.join(ROOT, "tests", "data", "bad")
    for name in sorted(os.listdir(bad)) if os.path.isdir(bad) else []:
        if name.endswith((".stl", ".vtk", ".vtp", ".obj", ".ply")):
            seeds.append(os.path.join(bad, name))  # 15 % of the mutants
    return seeds


NUMBER = re.compile(rb"-?\d+\.?\d*(?:[eE][-+]?\d+)?")


def mutate(data, rng, text):
    b = bytearray(data)
    ops = ["flip", "byte", "cut", "copy", "truncate", "insert"]
    if text:
        ops += ["number"] * 6 + ["lines", "scale", "count"]
    op = rng.choice(ops)
    n = len(b)
    if n == 0:
        return bytes(b"\x00"), "empty"
    if op == "flip":
        for _ in range(rng.randint(1, 8)):
            i = rng.randrange(n)
            b[i] ^= 1 << rng.randrange(8)
    elif op == "byte":
        for _ in range(rng.randint(1, 4)):
            b[rng.randrange(n)] = rng.randrange(256)
    elif op == "cut":
        i = rng.randrange(n)
        del b[i : i + rng.randint(1, max(1, n // 20))]
    elif op == "copy":
        i = rng.randrange(n)
        j = rng.randrange(n)
        b[j:j] = b[i : i + rng.randint(1, max(1, n // 20))]
    elif op == "truncate":
        del b[rng.randrange(n) :]
    elif op == "insert":
        i = rng.randrange(n)
        b[i:i] = bytes(rng.randrange(256) for _ in range(rng.randint(1, 16)))
    elif op == "number":
        nums = list(NUMBER.finditer(bytes(b)))
        if nums:
            for _ in range(rng.randint(1, 3)):
                if not nums:
                    break
                m = rng.choice(nums)
                try:
                    x = float(m.group())
                except ValueError:
                    x = 1.0
                y = rng.choice(
                    [
                        -x,
                        x * rng.choice([1e-3, 0.1, 3, 10, 1e3, 1e6]),
                        0.0,
                        float("nan"),
                        float("inf"),
                        1e308,
                        x + rng.uniform(-2, 2),
                        rng.randint(-5, 1 << 31),
                    ]
                )
                s = repr(y).encode()
                seg = bytes(b)
                b = bytearray(seg[: m.start()] + s + seg[m.end() :])
                nums = list(NUMBER.finditer(bytes(b)))
    elif op == "lines":
        lines = bytes(b).split(b"\n")
        if len(lines) > 2:
            i, j = rng.randrange(len(lines)), rng.randrange(len(lines))
            if rng.random() < 0.5:
                lines[i], lines[j] = lines[j], lines[i]
            else:
                lines[i:i] = [lines[j]] * rng.randint(1, 5)
        b = bytearray(b"\n".join(lines))
    elif op == "scale":
        f = rng.choice([1e-4, 1e-2, 10, 1e4])

        def sc(m):
            try:
                return repr(float(m.group()) * f).encode()
            except ValueError:
                return m.group()

        # coordinates only, not the header counts: lines of three numbers
        out = []
        for line in bytes(b).split(b"\n"):
            if len(NUMBER.findall(line)) == 3 and not line.strip().startswith(b"3 "):
                line = NUMBER.sub(sc, line)
            out.append(line)
        b = bytearray(b"\n".join(out))
    elif op == "count":
        m = re.search(rb"(element (vertex|face)|POINTS|POLYGONS) (\d+)", bytes(b))
        if m:
            k = int(m.group(3))
            new = str(rng.choice([0, k - 1, k + 1, k * 1000, 2**40])).encode()
            seg = bytes(b)
            b = bytearray(seg[: m.start(3)] + new + seg[m.end(3) :])
    return bytes(b), op


STAGES = ["ingest", "repair", "open", "midline", "thicken", "volume", "centreline",
          "coordinates", "probes", "fibres", "fields", "balloon", "bundle"]


# what each stage needs (mirrors `Stage::deps` in pipeline/src/steps)
DEPS = {"ingest": [], "repair": ["ingest"], "open": ["repair"], "midline": ["open"],
        "thicken": ["open"], "volume": ["thicken"], "centreline": ["volume"],
        "coordinates": ["volume", "centreline"], "probes": ["volume", "centreline"],
        "fibres": ["volume", "coordinates"], "fields": ["volume", "coordinates", "thicken"],
        "balloon": ["centreline"],
        "bundle": ["ingest", "repair", "open", "thicken", "volume", "centreline",
                   "coordinates", "probes", "fibres", "fields", "balloon"]}


def executed(until):
    """The stages a make runs, in order, when it stops after `until`."""
    need, todo = set(), [until or "bundle"]
    while todo:
        st = todo.pop()
        if st not in need:
            need.add(st)
            todo.extend(DEPS.get(st, []))
    return [st for st in STAGES if st in need]


def stage_of(stderr, until=None):
    """The stage a run stopped in: the one the runner says failed, else the
    one after the last that finished (a panic or a kill says nothing)."""
    failed = re.findall(r"\[\d+/\d+\] (\w+): failed after", stderr)
    if failed:
        return failed[-1]
    done = re.findall(r"\[\d+/\d+\] (\w+): (?:done|cached)", stderr)
    order = executed(until)
    if not done:
        return order[0]
    i = order.index(done[-1]) if done[-1] in order else -1
    return order[i + 1] if 0 <= i < len(order) - 1 else "after " + order[-1]


def run_one(pipeline, work, k, path, limit, until):
    case = os.path.join(work, "case%d" % k)
    t0 = time.time()
    try:
        r = subprocess.run(
            [pipeline, "make", path, "--out", case] + (["--until", until] if until else []),
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            timeout=2 * limit,
        )
        code, err = r.returncode, r.stderr.decode("utf-8", "replace")
    except subprocess.TimeoutExpired as e:
        code, err = "timeout", (e.stderr or b"").decode("utf-8", "replace")
    dt = time.time() - t0
    shutil.rmtree(case, ignore_errors=True)
    panic = (
        "panicked at" in err
        or code == 101
        or (isinstance(code, int) and code < 0)
        or "RUST_BACKTRACE" in err
    )
    last = [l for l in err.strip().split("\n") if l.strip()]
    return code, dt, panic, stage_of(err, until), (last[-1] if last else "")[:200]


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--mutants", type=int, default=10000)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--limit", type=float, default=60.0)
    ap.add_argument("--until", default=None)
    ap.add_argument("--pipeline", default=os.path.join(ROOT, "target", "release", "pipeline"))
    ap.add_argument("--keep", default=None)
    a = ap.parse_args()
    if not os.access(a.pipeline, os.X_OK):
        sys.exit("fuzz.py: no pipeline binary at %s (cargo build --release)" % a.pipeline)
    work = tempfile.mkdtemp(prefix="fuzz-")
    keep = a.keep or os.path.join(work, "kept")
    os.makedirs(keep, exist_ok=True)
    seeds = make_seeds(a.pipeline, work)
    rng = random.Random(a.seed)
    mutants = []
    good = [s for s in seeds if "/tests/data/bad/" not in s]
    bad = [s for s in seeds if "/tests/data/bad/" in s]
    for k in range(a.mutants):
        # mostly well-formed surfaces, whose mutants reach the geometry stages
        seed = rng.choice(bad if bad and rng.random() < 0.15 else good)
        data = open(seed, "rb").read()
        text = not (seed.endswith("_bin.stl") or seed.endswith("_bin.ply") or b"\0" in data[:200])
        ops = []
        for _ in range(rng.choice([1, 1, 2, 3])):
            data, op = mutate(data, rng, text)
            ops.append(op)
        ext = os.path.splitext(seed)[1]
        p = os.path.join(work, "m%05d%s" % (k, ext))
        open(p, "wb").write(data)
        mutants.append((k, p, os.path.basename(seed), "+".join(ops)))
    rows = []
    t0 = time.time()
    # SIGTERM (or Ctrl-C) stops the campaign: what ran is reported
    signal.signal(signal.SIGTERM, lambda *_: (_ for _ in ()).throw(KeyboardInterrupt()))
    ex = cf.ThreadPoolExecutor(a.jobs)
    futs = {
        ex.submit(run_one, a.pipeline, work, k, p, a.limit, a.until): (k, p, s, o)
        for (k, p, s, o) in mutants
    }
    try:
        for n, f in enumerate(cf.as_completed(futs), 1):
            k, p, s, o = futs[f]
            code, dt, panic, stage, last = f.result()
            rows.append((k, s, o, code, dt, panic, stage, last))
            if panic or dt > a.limit:
                shutil.copy(p, keep)
            if not (panic or dt > a.limit):
                os.remove(p)
            if n % 500 == 0:
                print("%d/%d mutants, %.0f s" % (n, len(mutants), time.time() - t0), file=sys.stderr)
    except KeyboardInterrupt:
        print("stopped after %d of %d mutants" % (len(rows), len(mutants)))
    ex.shutdown(wait=False, cancel_futures=True)
    rows.sort()
    with open(os.path.join(keep, "runs.tsv"), "w") as f:
        f.write("mutant\tseed\tops\texit\tseconds\tpanic\tstage\tlast line\n")
        for r in rows:
            f.write("\t".join(str(x) for x in r) + "\n")
    codes = collections.Counter(str(r[3]) for r in rows)
    print("%d mutants in %.0f s (%d at a time), seed %d%s" % (len(rows), time.time() - t0, a.jobs, a.seed,
          ", make --until %s" % a.until if a.until else ", whole makes"))
    print("exit status: " + ", ".join("%s: %d" % kv for kv in sorted(codes.items())))
    stops = collections.Counter(r[6] for r in rows if r[3] != 0)
    built = sum(1 for r in rows if r[3] == 0)
    print("built: %d; the others stopped in: " % built + ", ".join("%s: %d" % kv for kv in stops.most_common()))
    times = sorted(r[4] for r in rows)
    q = lambda f: times[min(len(times) - 1, int(f * len(times)))]
    print("seconds: median %.2f, 99th percentile %.1f, max %.1f" % (q(0.5), q(0.99), times[-1]))
    slow = [r for r in rows if r[4] > a.limit]
    panics = [r for r in rows if r[5]]
    print("runs past %.0f s: %d; panics: %d" % (a.limit, len(slow), len(panics)))
    for r in sorted(rows, key=lambda r: -r[4])[:10]:
        print("  %.1f s  m%05d (%s, %s) exit %s in %s: %s" % (r[4], r[0], r[1], r[2], r[3], r[6], r[7]))
    for r in panics:
        print("  PANIC m%05d (%s, %s) exit %s: %s" % (r[0], r[1], r[2], r[3], r[7]))
    if slow or panics:
        print("kept in %s; reproduce with: %s make %s/m<N>.<ext> --out x.case" % (keep, a.pipeline, keep))
    print("table: %s/runs.tsv" % keep)
    return 1 if panics else 0


if __name__ == "__main__":
    sys.exit(main())
