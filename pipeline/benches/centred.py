#!/usr/bin/env python3
"""How far a centreline and a reference path lie from the lumen's section centres.

Usage: centred.py SURFACE.vtp CENTRELINE.csv PATH.{jsn,csv} TO_CM

For interior points of our centreline (more than one radius from either end),
the surface is cut by the plane through the point square to the centreline's
tangent; the closed contour nearest the point is that section of the lumen, and
its centre (by length along the contour) is the section centre. Prints two
numbers, each a mean over those points divided by the median radius: our
point's distance to the section centre, and the reference path's (where the
path crosses the same plane, nearest the point, within two radii).

A reference path drawn off the lumen's middle shows here: it is then no
measure of a centreline to within a fraction of a radius. Needs numpy and
VTK's Python bindings (Debian: python3-vtk9); prints "- -" without them.
"""
import json
import sys

try:
    import numpy as np
    import vtk
    from vtk.util.numpy_support import vtk_to_numpy
except ImportError:
    print("- -")
    sys.exit(0)


def main():
    surf, cl_csv, path, to_cm = sys.argv[1], sys.argv[2], sys.argv[3], float(sys.argv[4])
    r = vtk.vtkXMLPolyDataReader()
    r.SetFileName(surf)
    r.Update()
    pd = r.GetOutput()
    head = open(cl_csv).readline().strip().split(",")
    cl = np.loadtxt(cl_csv, delimiter=",", skiprows=1)
    col = {h: i for i, h in enumerate(head)}
    pts = cl[:, [col["x"], col["y"], col["z"]]]
    tan = cl[:, [col["t_x"], col["t_y"], col["t_z"]]]
    s = cl[:, col["s"]]
    rad = cl[:, col["radius"]]
    med = float(np.median(rad))
    if path.endswith(".csv"):
        ref = np.loadtxt(path, delimiter=",", skiprows=1)[:, :3] * to_cm
    else:
        ref = np.array(json.load(open(path))["points"], dtype=float) * to_cm
    ours, theirs = [], []
    for k in range(len(pts)):
        if s[k] < rad[k] or s[-1] - s[k] < rad[k]:
            continue
        o, n = pts[k], tan[k] / np.linalg.norm(tan[k])
        plane = vtk.vtkPlane()
        plane.SetOrigin(*o)
        plane.SetNormal(*n)
        cut = vtk.vtkCutter()
        cut.SetCutFunction(plane)
        cut.SetInputData(pd)
        strip = vtk.vtkStripper()
        strip.SetInputConnection(cut.GetOutputPort())
        strip.JoinContiguousSegmentsOn()
        strip.Update()
        out = strip.GetOutput()
        if out.GetNumberOfPoints() == 0:
            continue
        p = vtk_to_numpy(out.GetPoints().GetData())
        centre = None
        for i in range(out.GetNumberOfCells()):
            c = out.GetCell(i)
            ids = [c.GetPointId(j) for j in range(c.GetNumberOfPoints())]
            q = p[ids]
            if len(q) < 3 or np.linalg.norm(q[0] - q[-1]) > 1e-6 * (1 + med):
                continue  # not closed
            seg = np.linalg.norm(np.diff(q, axis=0), axis=1)
            if seg.sum() <= 0:
                continue
            m = (0.5 * (q[:-1] + q[1:]) * seg[:, None]).sum(0) / seg.sum()
            if centre is None or np.linalg.norm(m - o) < np.linalg.norm(centre - o):
                centre = m
        if centre is None:
            continue
        d = (ref - o) @ n
        cross = [ref[i] + (ref[i + 1] - ref[i]) * d[i] / (d[i] - d[i + 1])
                 for i in range(len(ref) - 1) if d[i] * d[i + 1] < 0]
        cross = [x for x in cross if np.linalg.norm(x - o) < 2 * rad[k]]
        if not cross:
            continue
        x = min(cross, key=lambda x: np.linalg.norm(x - o))
        ours.append(np.linalg.norm(o - centre))
        theirs.append(np.linalg.norm(x - centre))
    if not ours:
        print("- -")
        return
    print(f"{np.mean(ours) / med:.3f} {np.mean(theirs) / med:.3f}")


main()
