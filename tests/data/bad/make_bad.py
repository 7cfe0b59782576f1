#!/usr/bin/env python3
"""Regenerate the corpus of malformed surface files (SPEC section 6).

Each file exercises one kind of damage; tests/e2e/cli.rs lists the message each
must produce. Run from this directory: python3 make_bad.py
"""
import math
import struct


def tri_record(a, b, c, n=(0.0, 0.0, 1.0)):
    return struct.pack("<12fH", *n, *a, *b, *c, 0)


def binary(tris, count=None, header=b"binary test file"):
    body = b"".join(tri_record(*t) for t in tris)
    n = len(tris) if count is None else count
    return header.ljust(80, b" ") + struct.pack("<I", n) + body


# a closed tetrahedron, small enough to read at a glance
P = [(0.0, 0.0, 0.0), (1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)]
TET = [(P[0], P[2], P[1]), (P[0], P[1], P[3]), (P[1], P[2], P[3]), (P[0], P[3], P[2])]


def write(name, data):
    with open(name, "wb") as f:
        f.write(data)


write("empty.stl", b"")
good = binary(TET)
write("truncated.stl", good[:-17])
write("count_mismatch.stl", binary(TET, count=3))
nan = bytearray(good)
struct.pack_into("<f", nan, 84 + 50 * 2 + 12 + 4, math.nan)
write("nan.stl", bytes(nan))
write("zero_triangles.stl", binary([], count=0))
write("zero_triangles_ascii.stl", b"solid empty\nendsolid empty\n")
write("image.stl", b"\x89PNG\r\n\x1a\n" + bytes(range(256)) * 2)
write("text.stl", b"This is a clinical note, not a mesh.\n" * 5)
write("short.stl", bytes([7] * 50))
write(
    "ascii_syntax.stl",
    b"solid s\n facet normal 0 0 1\n  outer loop\n   vertex 0 0 1,5\n"
    b"   vertex 1 0 0\n   vertex 0 1 0\n  endloop\n endfacet\nendsolid s\n",
)
write(
    "ascii_inf.stl",
    b"solid s\n facet normal 0 0 1\n  outer loop\n   vertex 0 0 0\n"
    b"   vertex 1 0 inf\n   vertex 0 1 0\n  endloop\n endfacet\nendsolid s\n",
)
write(
    "ascii_quad.stl",
    b"solid s\n facet normal 0 0 1\n  outer loop\n   vertex 0 0 0\n"
    b"   vertex 1 0 0\n   vertex 1 1 0\n   vertex 0 1 0\n  endloop\n endfacet\nendsolid s\n",
)
write(
    "ascii_truncated.stl",
    b"solid s\n facet normal 0 0 1\n  outer loop\n   vertex 0 0 0\n   vertex 1 0 0\n",
)
write(
    "vtk_index.vtk",
    b"# vtk DataFile Version 2.0\nbad index\nASCII\nDATASET POLYDATA\nPOINTS 3 float\n"
    b"0 0 0 1 0 0 0 1 0\nPOLYGONS 2 8\n3 0 1 2\n3 0 1 9\n",
)
write(
    "vtk_volume.vtk",
    b"# vtk DataFile Version 2.0\nvolume\nASCII\nDATASET UNSTRUCTURED_GRID\nPOINTS 4 float\n"
    b"0 0 0 1 0 0 0 1 0 0 0 1\nCELLS 1 5\n4 0 1 2 3\nCELL_TYPES 1\n10\n",
)
write("gzip.stl", b"\x1f\x8b\x08\x00" + bytes(100))
# a flat square: no tube, so no radius to infer units from
Q = [(0.0, 0.0, 0.0), (1.0, 0.0, 0.0), (1.0, 1.0, 0.0), (0.0, 1.0, 0.0)]
write("flat_sheet.stl", binary([(Q[0], Q[1], Q[2]), (Q[0], Q[2], Q[3])]))
# every triangle has two equal corners
write("degenerate_only.stl", binary([(P[0], P[0], P[1]), (P[2], P[3], P[3])]))
