"""What dolfinx reads from a case bundle, as JSON on stdout.

usage: python3 read_dolfinx.py BUNDLE_DIR

mesh.msh goes through gmsh's Python API and dolfinx.io.gmshio.model_to_mesh
(dolfinx 0.5's read_from_msh has a bug that returns nothing); mesh.xdmf,
mesh_facets.xdmf and mesh_tags.xdmf through XDMFFile, with HDF5 encoding
when the bundle has mesh.h5 and ASCII (inline XML) otherwise. Under mpirun
every rank reads its part; the counts are summed over the ranks.
"""
import os
import json
import sys

import gmsh
import numpy as np
from mpi4py import MPI
from dolfinx.io import XDMFFile, gmshio

b = sys.argv[1]
out = {}


comm = MPI.COMM_WORLD


def counts(tags):
    """Tag value -> entities, over the entities each rank owns."""
    dim = tags.dim
    owned = tags.mesh.topology.index_map(dim).size_local
    v, n = np.unique(tags.values[tags.indices < owned], return_counts=True)
    local = {str(int(a)): int(c) for a, c in zip(v, n)}
    total = {}
    for part in comm.allgather(local):
        for k, c in part.items():
            total[k] = total.get(k, 0) + c
    return total


def owned(mesh, dim):
    return comm.allreduce(int(mesh.topology.index_map(dim).size_local))


gmsh.initialize()
gmsh.option.setNumber("General.Terminal", 0)
gmsh.merge(f"{b}/mesh.msh")
mesh, ct, ft = gmshio.model_to_mesh(gmsh.model, comm, 0, gdim=3)
gmsh.finalize()
out["msh"] = {
    "cells": owned(mesh, 3),
    "nodes": owned(mesh, 0),
    "cell_tags": counts(ct),
    "facet_tags": counts(ft),
}

hdf5 = os.path.exists(f"{b}/mesh.h5")
enc = XDMFFile.Encoding.HDF5 if hdf5 else XDMFFile.Encoding.ASCII
with XDMFFile(comm, f"{b}/mesh.xdmf", "r", encoding=enc) as f:
    mesh = f.read_mesh(name="mesh")
    regions = f.read_meshtags(mesh, name="mesh")
mesh.topology.create_connectivity(2, 3)
with XDMFFile(comm, f"{b}/mesh_facets.xdmf", "r", encoding=enc) as f:
    facets = f.read_meshtags(mesh, name="facets")
tags = {}
with XDMFFile(comm, f"{b}/mesh_tags.xdmf", "r", encoding=enc) as f:
    for name in ["regions", "boundary", "groups"]:
        tags[name] = counts(f.read_meshtags(mesh, name=name))
out["xdmf"] = {
    "encoding": "hdf5" if hdf5 else "ascii",
    "ranks": comm.size,
    "cells": owned(mesh, 3),
    "nodes": owned(mesh, 0),
    "regions": counts(regions),
    "boundary": counts(facets),
    "tags": tags,
}
if comm.rank == 0:
    print(json.dumps(out))
