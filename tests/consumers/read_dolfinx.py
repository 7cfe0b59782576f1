"""What dolfinx reads from a case bundle, as JSON on stdout.

usage: python3 read_dolfinx.py BUNDLE_DIR

mesh.msh goes through gmsh's Python API and dolfinx.io.gmshio.model_to_mesh
(dolfinx 0.5's read_from_msh has a bug that returns nothing); mesh.xdmf and
mesh_facets.xdmf through XDMFFile with ASCII (inline XML) encoding.
"""
import json
import sys

import gmsh
import numpy as np
from mpi4py import MPI
from dolfinx.io import XDMFFile, gmshio

b = sys.argv[1]
out = {}


def counts(tags):
    v, n = np.unique(tags.values, return_counts=True)
    return {str(int(a)): int(c) for a, c in zip(v, n)}


gmsh.initialize()
gmsh.option.setNumber("General.Terminal", 0)
gmsh.merge(f"{b}/mesh.msh")
mesh, ct, ft = gmshio.model_to_mesh(gmsh.model, MPI.COMM_WORLD, 0, gdim=3)
gmsh.finalize()
out["msh"] = {
    "cells": int(mesh.topology.index_map(3).size_local),
    "nodes": int(mesh.geometry.x.shape[0]),
    "cell_tags": counts(ct),
    "facet_tags": counts(ft),
}

enc = XDMFFile.Encoding.ASCII
with XDMFFile(MPI.COMM_WORLD, f"{b}/mesh.xdmf", "r", encoding=enc) as f:
    mesh = f.read_mesh(name="mesh")
    regions = f.read_meshtags(mesh, name="mesh")
mesh.topology.create_connectivity(2, 3)
with XDMFFile(MPI.COMM_WORLD, f"{b}/mesh_facets.xdmf", "r", encoding=enc) as f:
    facets = f.read_meshtags(mesh, name="facets")
out["xdmf"] = {
    "cells": int(mesh.topology.index_map(3).size_local),
    "nodes": int(mesh.geometry.x.shape[0]),
    "regions": counts(regions),
    "boundary": counts(facets),
}
print(json.dumps(out))
