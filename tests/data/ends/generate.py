#!/usr/bin/env python3
"""The small surfaces of the end-kind tests (no dependencies; binary STL, cm).
Run from this folder: `python3 generate.py`.

- blind_end.stl     a tube (radius 1.5, 12 long, along x) open at x = 0 and closed by a
                    hemispherical dome at the other end, as a caecum or an appendix is
- domed.stl         the same tube closed by domes at both ends (rounded ends, no opening)
- side_opening.stl  the tube open at both ends with a window cut in its side (a side
                    branch's stub): three openings
- ring.stl          a torus (tube radius 1, ring radius 4): a closed ring, not a tube segment
- pouch.stl         a caecum-like sac: open at x = 0 (radius 1.5), it swells to radius 2.4
                    and closes with a dome 7 along x; shorter than three of its radii
- narrow.stl        an open tube of radius 0.36, 5 long (an appendix's size): narrower than a
                    colon's 0.5 cm wall
- bulbous.stl       a tube of radius 1.5 open at x = 0 that swells over 3 into a bulb of
                    radius 2.6 closing at x = 16 (a rectal or sigmoid piece with a bulbous end)
- appendix_mm.stl   an appendix in mm: radius 3, 20 long, open at x = 0 and domed at the tip,
                    with triangles of about 1 mm (a scanner's); in cm it would be a plausible
                    caecum 20 cm long
- tube.off          an open tube (radius 1.5, 12 long) as OFF with quad faces, as CGAL writes
- valve.stl         an ileocaecal valve's shape: a short funnel open at both ends, radius 1.1
                    narrowing to 0.8 over 0.6 (shorter than it is wide): not a tube segment
- nested_walls.stl  an atlas organ's wall as two separate surfaces: the open tube (radius 1.5,
                    12 long) and, 0.3 inside it, its inner wall (radius 1.2, 0.2 shorter at
                    each end), not joined anywhere
- fused.stl         a U-loop (radius 1.5, limbs 10 long, lumens 1 apart, open ends) whose first
                    limb bulges 0.3 into the second over a patch near its middle, as a
                    segmentation fuses two loops where they touch
- two_segments.stl  two open tubes side by side in one file (radius 1.5 and 1.4, 12 long, 5 apart),
                    as an export that holds two segments
- organ.glb         binary glTF in metres, as an atlas ships an organ: two named meshes, the
                    open tube (`sigmoid`) and the tube with a dome (`rectum`), the second
                    placed by its node 0.05 m along y
"""
import math

N = 32          # around
R = 1.5         # tube radius
L = 12.0        # tube length
H = 0.4         # ring spacing along x


def tube_rings():
    n_along = int(round(L / H))
    return [[(L * j / n_along, R * math.cos(2 * math.pi * i / N), R * math.sin(2 * math.pi * i / N))
             for i in range(N)] for j in range(n_along + 1)]


def dome(at_x, direction, levels=6):
    """Rings of a hemisphere from the tube's rim (excluded) to the pole."""
    rings = []
    for k in range(1, levels):
        a = (math.pi / 2) * k / levels
        x = at_x + direction * R * math.sin(a)
        r = R * math.cos(a)
        rings.append([(x, r * math.cos(2 * math.pi * i / N), r * math.sin(2 * math.pi * i / N))
                      for i in range(N)])
    pole = (at_x + direction * R, 0.0, 0.0)
    return rings, pole


def strip(a, b, skip=lambda i: False):
    """Triangles between two rings of N points (a then b along the tube)."""
    out = []
    for i in range(N):
        if skip(i):
            continue
        j = (i + 1) % N
        out.append((a[i], b[i], b[j]))
        out.append((a[i], b[j], a[j]))
    return out


def fan(ring, pole, outward):
    out = []
    for i in range(N):
        j = (i + 1) % N
        out.append((ring[i], ring[j], pole) if outward else (ring[j], ring[i], pole))
    return out


def build(dome_start, dome_end, window=False):
    rings = tube_rings()
    tris = []
    mid = len(rings) // 2
    for j in range(len(rings) - 1):
        # a window of 8 × 6 quads on the +y side near the middle
        skip = (lambda i, j=j: window and abs(j - mid) < 4 and (i < 4 or i >= N - 4))
        tris += strip(rings[j], rings[j + 1], skip)
    if dome_end:
        d, pole = dome(L, +1)
        chain = [rings[-1]] + d
        for a, b in zip(chain, chain[1:]):
            tris += strip(a, b)
        tris += fan(chain[-1], pole, True)
    if dome_start:
        d, pole = dome(0.0, -1)
        chain = [rings[0]] + d
        for a, b in zip(chain, chain[1:]):
            tris += strip(b, a)
        tris += fan(chain[-1], pole, False)
    return tris


def torus(big=4.0, small=1.0, nu=48, nv=16):
    P = lambda u, v: ((big + small * math.cos(v)) * math.cos(u),
                      (big + small * math.cos(v)) * math.sin(u),
                      small * math.sin(v))
    tris = []
    for a in range(nu):
        for b in range(nv):
            u0, u1 = 2 * math.pi * a / nu, 2 * math.pi * (a + 1) / nu
            v0, v1 = 2 * math.pi * b / nv, 2 * math.pi * (b + 1) / nv
            tris.append((P(u0, v0), P(u1, v0), P(u1, v1)))
            tris.append((P(u0, v0), P(u1, v1), P(u0, v1)))
    return tris


def write(name, tris):
    """Binary STL."""
    import struct
    with open(name, "wb") as f:
        f.write(b"end-kind test surface".ljust(80, b" "))
        f.write(struct.pack("<I", len(tris)))
        for t in tris:
            f.write(struct.pack("<3f", 0.0, 0.0, 0.0))
            for p in t:
                f.write(struct.pack("<3f", *p))
            f.write(b"\0\0")


def revolve(profile, pole=None, n=N):
    """Triangles of the surface of revolution about x of [(x, r), ...], open at the first
    point, closed by a pole at x = `pole` after the last when given; normals outward."""
    rings = [[(x, r * math.cos(2 * math.pi * i / n), r * math.sin(2 * math.pi * i / n))
              for i in range(n)] for x, r in profile]
    tris = []
    for a, b in zip(rings, rings[1:]):
        tris += strip(a, b)
    if pole is not None:
        tris += fan(rings[-1], (pole, 0.0, 0.0), True)
    return tris


def pouch():
    prof = []
    for k in range(9):                      # the neck swells from 1.5 to 2.4 over 3
        x = 3.0 * k / 8
        prof.append((x, 1.5 + 0.9 * (1 - math.cos(math.pi * k / 8)) / 2))
    for k in range(1, 8):                   # a dome of 2.4 × 4 to x = 7
        a = (math.pi / 2) * k / 8
        prof.append((3.0 + 4.0 * math.sin(a), 2.4 * math.cos(a)))
    return revolve(prof, pole=7.0)


def bulbous():
    prof = [(0.4 * k, 1.5) for k in range(26)]
    for k in range(1, 9):                   # the swelling, 1.5 to 2.6 over 3
        prof.append((10.0 + 3.0 * k / 8, 1.5 + 1.1 * (1 - math.cos(math.pi * k / 8)) / 2))
    for k in range(1, 10):                  # a dome of 2.6 × 3 to x = 16
        a = (math.pi / 2) * k / 10
        prof.append((13.0 + 3.0 * math.sin(a), 2.6 * math.cos(a)))
    return revolve(prof, pole=16.0)


def appendix_mm():
    global N
    prof = [(20.0 * k / 20, 3.0) for k in range(21)]
    for k in range(1, 4):
        a = (math.pi / 2) * k / 4
        prof.append((20.0 + 3.0 * math.sin(a), 3.0 * math.cos(a)))
    n, N = N, 18                            # 1 mm round the 3 mm radius
    tris = revolve(prof, pole=23.0, n=18)
    N = n
    return tris


def write_off(name):
    """The open tube as OFF: indexed vertices, one quad per face."""
    rings = tube_rings()
    with open(name, "w") as f:
        f.write("OFF\n# an open tube, radius 1.5, 12 long, along x (cm)\n")
        f.write(f"{len(rings) * N} {(len(rings) - 1) * N} 0\n")
        for ring in rings:
            for p in ring:
                f.write("%.6f %.6f %.6f\n" % p)
        for j in range(len(rings) - 1):
            for i in range(N):
                a, b = j * N + i, j * N + (i + 1) % N
                f.write(f"4 {a} {a + N} {b + N} {b}\n")


write("blind_end.stl", build(False, True))
write("pouch.stl", pouch())
write("narrow.stl", revolve([(5.0 * k / 40, 0.36) for k in range(41)]))
write("domed.stl", build(True, True))
write("side_opening.stl", build(False, False, window=True))
write("ring.stl", torus())
write("bulbous.stl", bulbous())
write("appendix_mm.stl", appendix_mm())
write_off("tube.off")


def write_glb(name, meshes):
    """Binary glTF 2.0: one node and mesh per (name, triangles, translation), in metres;
    positions f32 per corner (unindexed), as exporters often write them."""
    import json
    import struct
    bin_ = b""
    views, accessors, gl_meshes, nodes = [], [], [], []
    for k, (mname, tris, offset) in enumerate(meshes):
        pts = [tuple(c / 100.0 for c in p) for t in tris for p in t]    # cm -> m
        data = b"".join(struct.pack("<3f", *p) for p in pts)
        views.append({"buffer": 0, "byteOffset": len(bin_), "byteLength": len(data)})
        lo = [min(p[i] for p in pts) for i in range(3)]
        hi = [max(p[i] for p in pts) for i in range(3)]
        accessors.append({"bufferView": k, "componentType": 5126, "count": len(pts),
                          "type": "VEC3", "min": lo, "max": hi})
        gl_meshes.append({"name": mname, "primitives": [{"attributes": {"POSITION": k}}]})
        nodes.append({"mesh": k, "translation": list(offset)})
        bin_ += data
    doc = {"asset": {"version": "2.0", "generator": "generate.py"}, "scene": 0,
           "scenes": [{"nodes": list(range(len(nodes)))}], "nodes": nodes,
           "meshes": gl_meshes, "accessors": accessors, "bufferViews": views,
           "buffers": [{"byteLength": len(bin_)}]}
    j = json.dumps(doc).encode()
    j += b" " * (-len(j) % 4)
    bin_ += b"\0" * (-len(bin_) % 4)
    total = 12 + 8 + len(j) + 8 + len(bin_)
    with open(name, "wb") as f:
        f.write(b"glTF" + struct.pack("<II", 2, total))
        f.write(struct.pack("<I", len(j)) + b"JSON" + j)
        f.write(struct.pack("<I", len(bin_)) + b"BIN\0" + bin_)


write_glb("organ.glb", [("sigmoid", build(False, False), (0.0, 0.0, 0.0)),
                        ("rectum", build(False, True), (0.0, 0.05, 0.0))])
write("nested_walls.stl",
      revolve([(0.4 * k, 1.5) for k in range(31)])
      + revolve([(0.2 + 0.39 * k, 1.2) for k in range(31)]))
def fused(r=1.5, limb=10.0, gap=1.0, depth=0.3, ds=0.25):
    bend = r + 0.5 * gap
    total = 2 * limb + math.pi * bend
    n_along = int(round(total / ds))
    rings = []
    for k in range(n_along + 1):
        s = total * k / n_along
        if s <= limb:
            c, t = (s, 0.0), (1.0, 0.0)
        elif s <= limb + math.pi * bend:
            a = (s - limb) / bend - math.pi / 2
            c, t = (limb + bend * math.cos(a), bend + bend * math.sin(a)), (-math.sin(a), math.cos(a))
        else:
            c, t = (limb - (s - limb - math.pi * bend), 2 * bend), (-1.0, 0.0)
        nrm = (-t[1], t[0])          # in-plane normal; the other is z
        ring = []
        for i in range(N):
            a = 2 * math.pi * i / N
            x = c[0] + r * math.cos(a) * nrm[0]
            y = c[1] + r * math.cos(a) * nrm[1]
            z = r * math.sin(a)
            if s < limb:                 # the first limb's side facing the second
                bump = math.exp(-((x - 0.5 * limb) / 0.8) ** 2 - (z / 0.8) ** 2)
                y += (gap + depth) * bump * min(max(y / r, 0.0), 1.0) ** 2
            ring.append((x, y, z))
        rings.append(ring)
    tris = []
    for a, b in zip(rings, rings[1:]):
        tris += strip(a, b)
    return tris


write("fused.stl", fused())
write("two_segments.stl",
      revolve([(0.4 * k, 1.5) for k in range(31)])
      + [tuple((x, y + 5.0, z) for x, y, z in t) for t in revolve([(0.4 * k, 1.4) for k in range(31)])])
write("valve.stl", revolve([(0.075 * k, 1.1 - 0.3 * (k / 8) ** 0.7) for k in range(9)]))
