"""What legacy FEniCS (DOLFIN) reads from a case bundle, as JSON on stdout.

usage: python3 read_dolfin.py BUNDLE_DIR
"""
import json
import sys

import dolfin as df
import numpy as np

b = sys.argv[1]
mesh = df.Mesh(f"{b}/mesh.xml")
mesh.init(2, 3)
out = {"vertices": mesh.num_vertices(), "cells": mesh.num_cells()}


def tags(path, dim):
    mvc = df.MeshValueCollection("size_t", mesh, path)
    mf = df.MeshFunction("size_t", mesh, mvc)
    a = mf.array()
    unset = np.iinfo(a.dtype).max
    counts = {str(int(k)): int((a == k).sum()) for k in np.unique(a) if k != unset}
    return mf, counts


mf, out["boundaries"] = tags(f"{b}/mesh_boundaries.xml", 2)
# every tagged facet is on the boundary
out["tagged_facets_exterior"] = all(f.exterior() for f in df.facets(mesh) if mf[f] != np.iinfo(mf.array().dtype).max)
_, out["groups"] = tags(f"{b}/mesh_groups.xml", 2)
_, out["regions"] = tags(f"{b}/mesh_regions.xml", 3)
out["volume"] = float(df.assemble(df.Constant(1.0) * df.dx(domain=mesh)))
print(json.dumps(out))
