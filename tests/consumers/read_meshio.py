"""What meshio reads from a case bundle, as JSON on stdout.

usage: python read_meshio.py BUNDLE_DIR
"""
import json
import sys

import jsonschema
import meshio
import numpy as np

b = sys.argv[1]
out = {}

# the manifest follows the schema the bundle carries
with open(f"{b}/case.json") as f, open(f"{b}/case.schema.json") as g:
    jsonschema.validate(json.load(f), json.load(g))
out["schema_valid"] = True

m = meshio.read(f"{b}/mesh.msh")
sets = {}
for name, blocks in m.cell_sets.items():
    sets[name] = int(sum(len(x) for x in blocks if x is not None))
out["msh"] = {
    "points": int(len(m.points)),
    "cells": {t: int(sum(len(c.data) for c in m.cells if c.type == t)) for t in {c.type for c in m.cells}},
    "groups": {k: [int(v[0]), int(v[1])] for k, v in m.field_data.items()},
    "group_elements": sets,
}


def summary(mesh):
    return {
        "points": int(len(mesh.points)),
        "tetra": int(sum(len(c.data) for c in mesh.cells if c.type == "tetra")),
        "point_data": {k: [list(np.shape(v)), float(np.sum(v))] for k, v in mesh.point_data.items()},
        "cell_data": {
            k: [list(np.shape(v[0])), float(np.sum(v[0]))] for k, v in mesh.cell_data.items()
        },
        "points_sum": float(np.sum(mesh.points)),
    }


out["vtu"] = summary(meshio.read(f"{b}/mesh.vtu"))
out["xdmf"] = summary(meshio.read(f"{b}/mesh.xdmf"))
f = meshio.read(f"{b}/mesh_facets.xdmf")
out["facets"] = {
    "triangles": int(sum(len(c.data) for c in f.cells if c.type == "triangle")),
    "tags": {
        k: {str(int(t)): int(n) for t, n in zip(*np.unique(v[0], return_counts=True))}
        for k, v in f.cell_data.items()
    },
}
# the tagged boundary triangles over the mesh's nodes, Int32 tags
bv = meshio.read(f"{b}/boundary.vtu")
out["boundary_vtu"] = {
    "points": int(len(bv.points)),
    "triangles": int(sum(len(c.data) for c in bv.cells if c.type == "triangle")),
    "dtypes": {k: str(v[0].dtype) for k, v in bv.cell_data.items()},
    "tags": {
        k: {str(int(t)): int(n) for t, n in zip(*np.unique(v[0], return_counts=True))}
        for k, v in bv.cell_data.items()
    },
}
out["region_dtype"] = {
    "vtu": str(meshio.read(f"{b}/mesh.vtu").cell_data["region"][0].dtype),
}
# second bodies (a balloon)
with open(f"{b}/case.json") as g:
    bodies = json.load(g).get("bodies", [])
out["bodies"] = {}
for body in bodies:
    m = meshio.read(f"{b}/{body['name']}.msh")
    v = meshio.read(f"{b}/{body['name']}.vtu")
    out["bodies"][body["name"]] = {
        "tetra": int(sum(len(c.data) for c in m.cells if c.type == "tetra")),
        "vtu_tetra": int(sum(len(c.data) for c in v.cells if c.type == "tetra")),
        "group_elements": {k: int(sum(len(x) for x in blocks if x is not None)) for k, blocks in m.cell_sets.items()},
    }
print(json.dumps(out))
