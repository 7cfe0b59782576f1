"""What ParaView reads from a case bundle, as JSON on stdout.

usage: pvpython read_paraview.py BUNDLE_DIR

mesh.xdmf and mesh_facets.xdmf through ParaView's XDMF 3 reader
(Xdmf3ReaderS, the one ParaView picks for XDMF 3 files) and its XDMF 2
reader; boundary.vtm through the VTK multiblock reader (its blocks' names).
"""
import json
import sys

from paraview import servermanager as sm
from paraview import simple
from paraview.vtk.numpy_interface import dataset_adapter as dsa

b = sys.argv[1]
out = {}


def grid(reader):
    reader.UpdatePipeline()
    data = sm.Fetch(reader)
    if data.IsA("vtkMultiBlockDataSet"):
        data = data.GetBlock(0)
    w = dsa.WrapDataObject(data)
    return {
        "points": int(data.GetNumberOfPoints()),
        "cells": int(data.GetNumberOfCells()),
        "point_arrays": sorted(w.PointData.keys()),
        "cell_arrays": sorted(w.CellData.keys()),
        "sum_s": float(w.PointData["s"].sum()) if "s" in w.PointData.keys() else None,
        "tags": {
            k: {str(int(v)): int((w.CellData[k] == v).sum()) for v in set(w.CellData[k].tolist())}
            for k in ("boundary", "groups", "region")
            if k in w.CellData.keys()
        },
    }


for name, make in [
    ("xdmf3", lambda f: simple.Xdmf3ReaderS(FileName=[f])),
    ("xdmf2", lambda f: simple.XDMFReader(FileNames=[f])),
]:
    out[name] = {"mesh": grid(make(f"{b}/mesh.xdmf")), "facets": grid(make(f"{b}/mesh_facets.xdmf"))}
vtm = simple.XMLMultiBlockDataReader(FileName=[f"{b}/boundary.vtm"])
vtm.UpdatePipeline()
mb = sm.Fetch(vtm)
it = mb.NewIterator()
it.InitTraversal()
blocks = {}
while not it.IsDoneWithTraversal():
    name = it.GetCurrentMetaData().Get(mb.NAME())
    blocks[name] = int(it.GetCurrentDataObject().GetNumberOfCells())
    it.GoToNextItem()
out["vtm_blocks"] = blocks
print(json.dumps(out))
