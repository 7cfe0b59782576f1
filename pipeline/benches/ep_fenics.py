#!/usr/bin/env python3
"""SPEC §4.1 in legacy FEniCS (dolfin 2019.2): a reference implementation of
`pipeline solve --physics ep`, for measuring both on one bundle.

The same model and discretisation as ours:
- P1 on the bundle's tetrahedra (mesh.xml, nodes in the bundle's order);
- the two-layer Aliev model with Table 1 from parameters.toml's [ep];
- each step, the explicit reaction and coupling at the nodes (u's, v's), then
  implicit diffusion (M + Δt D K) u^{n+1} = M u*, K = ∫ d_scale ∇u·∇w, with
  the consistent mass matrix, for each layer;
- the reaction multiplier per node is the volume-weighted mean of the cells'
  reaction_scale; ε_i per node; both fields, and d_scale, read from
  mesh.xdmf (its arrays in mesh.h5, or inline XML data);
- the initial state is rest (every u and v zero), the probes' nodes the
  nearest to probes.csv's points.

Usage: ep_fenics.py BUNDLE T_END OUT_DIR [lu|cg]
  lu: MUMPS, the factorisations made once and reused; cg: CG with hypre's
  BoomerAMG. Writes OUT_DIR/probes.csv (t, us_k…, ui_k…: the layout of
  ours) and OUT_DIR/timing.json (ms per step: the loop's mean and the least
  of 10-step windows, the reaction's share).
"""
import json
import os
import sys
import time
import tomllib
import xml.etree.ElementTree as ET

import numpy as np
from dolfin import (DOLFIN_EPS, Function, FunctionSpace, KrylovSolver, LUSolver, Mesh,
                    TestFunction, TrialFunction, assemble, dx, grad, inner, parameters,
                    vertex_to_dof_map)

bundle, t_end, out = sys.argv[1], float(sys.argv[2]), sys.argv[3]
method = sys.argv[4] if len(sys.argv) > 4 else "lu"
dt = 0.1
parameters["linear_algebra_backend"] = "PETSc"

with open(os.path.join(bundle, "parameters.toml"), "rb") as f:
    ep = tomllib.load(f)["ep"]


def xdmf_fields(path):
    """(name, centre) → values of mesh.xdmf's attributes (HDF5 or inline XML)."""
    fields = {}
    for a in ET.parse(path).getroot().iter("Attribute"):
        item = a.find("DataItem")
        dims = [int(d) for d in item.get("Dimensions").split()]
        if item.get("Format") == "HDF":
            import h5py  # Debian: python3-h5py
            file, name = item.text.strip().split(":")
            with h5py.File(os.path.join(os.path.dirname(path), file), "r") as h:
                v = np.asarray(h[name], dtype=float).reshape(dims)
        else:
            v = np.array(item.text.split(), dtype=float).reshape(dims)
        fields[(a.get("Name"), a.get("Center"))] = v
    return fields


mesh = Mesh(os.path.join(bundle, "mesh.xml"))
fields = xdmf_fields(os.path.join(bundle, "mesh.xdmf"))
eps_i_node = fields[("epsilon_i", "Node")]
d_scale = fields[("d_scale", "Cell")]
reaction_scale = fields[("reaction_scale", "Cell")]

V = FunctionSpace(mesh, "P", 1)
Q = FunctionSpace(mesh, "DG", 0)
v2d = vertex_to_dof_map(V)  # vertex index → dof
n = mesh.num_vertices()
ds = Function(Q)
cell_dof = np.array([Q.dofmap().cell_dofs(c)[0] for c in range(mesh.num_cells())])
values = np.empty(mesh.num_cells())
values[cell_dof] = d_scale
ds.vector().set_local(values)
ds.vector().apply("insert")

# per-node ρ: volume-weighted mean of the cells' reaction_scale
cells = mesh.cells()
xyz = mesh.coordinates()
e1, e2, e3 = (xyz[cells[:, k]] - xyz[cells[:, 0]] for k in (1, 2, 3))
vol = np.abs(np.einsum("ij,ij->i", e1, np.cross(e2, e3))) / 6.0
num, den = np.zeros(n), np.zeros(n)
for k in range(4):
    np.add.at(num, cells[:, k], vol * reaction_scale)
    np.add.at(den, cells[:, k], vol)
rho_node = np.where(den > 0, num / np.maximum(den, DOLFIN_EPS), 1.0)

# node arrays in dof order
def to_dofs(node_values):
    a = np.empty(n)
    a[v2d] = node_values
    return a


eps_i, rho = to_dofs(eps_i_node), to_dofs(rho_node)

u, w = TrialFunction(V), TestFunction(V)
M = assemble(u * w * dx)
K = assemble(ds * inner(grad(u), grad(w)) * dx)
A_s, A_i = M.copy(), M.copy()
A_s.axpy(dt * ep["d_s"], K, True)
A_i.axpy(dt * ep["d_i"], K, True)


def make_solver(A):
    if method == "lu":
        s = LUSolver(A, "mumps")
    else:
        s = KrylovSolver("cg", "hypre_amg")
        s.set_operator(A)
        s.parameters["relative_tolerance"] = 1e-10
        s.parameters["absolute_tolerance"] = 1e-14
        s.parameters["nonzero_initial_guess"] = True
    return s


t0 = time.perf_counter()
sol_s, sol_i = make_solver(A_s), make_solver(A_i)
setup = time.perf_counter() - t0

# probes: the nearest nodes to probes.csv's points
probes = np.loadtxt(os.path.join(bundle, "probes.csv"), delimiter=",", skiprows=1)
probe_nodes = [int(np.argmin(((xyz - p[1:4]) ** 2).sum(axis=1))) for p in probes]
probe_dofs = v2d[probe_nodes]

us_f, ui_f = Function(V), Function(V)
bs, bi = us_f.vector().copy(), ui_f.vector().copy()
us, vs, ui, vi = (np.zeros(n) for _ in range(4))
m = ep
steps = int(round(t_end / dt))
rows = []
step_times, react_time = [], 0.0
for k in range(1, steps + 1):
    ts = time.perf_counter()
    fs = m["alpha_s"] * m["d_si"] * (us - ui)
    fi = m["alpha_i"] * m["d_is"] * (us - ui)
    rs = rho * m["k_s"] * us * (us - m["a_s"]) * (1.0 - us)
    ri = rho * m["k_i"] * ui * (ui - m["a_i"]) * (1.0 - ui)
    us, vs, ui, vi = (us + dt * (rs - vs + fs),
                      vs + dt * m["epsilon_s"] * (m["lambda_s"] * (us - m["beta_s"]) - vs),
                      ui + dt * (ri - vi + fi),
                      vi + dt * eps_i * (m["lambda_i"] * (ui - m["beta_i"]) - vi))
    tr = time.perf_counter()
    react_time += tr - ts
    for sol, x, f, b in ((sol_s, us, us_f, bs), (sol_i, ui, ui_f, bi)):
        f.vector().set_local(x)
        f.vector().apply("insert")
        M.mult(f.vector(), b)
        sol.solve(f.vector(), b)  # the last solution is CG's initial guess
        x[:] = f.vector().get_local()
    step_times.append(time.perf_counter() - ts)
    if k % 10 == 0:
        rows.append([k * dt] + list(us[probe_dofs]) + list(ui[probe_dofs]))

os.makedirs(out, exist_ok=True)
np_probes = len(probe_dofs)
header = "t," + ",".join(f"us_{j}" for j in range(np_probes)) + "," + \
    ",".join(f"ui_{j}" for j in range(np_probes))
np.savetxt(os.path.join(out, "probes.csv"), np.array(rows), delimiter=",", header=header,
           comments="", fmt="%.17g")
st = np.array(step_times)
windows = st[: len(st) // 10 * 10].reshape(-1, 10).mean(axis=1)
timing = {
    "method": method, "nodes": n, "cells": mesh.num_cells(), "steps": steps,
    "ms_per_step_mean": 1e3 * st.mean(), "ms_per_step_min_of_10": 1e3 * windows.min(),
    "reaction_ms_per_step": 1e3 * react_time / steps, "setup_seconds": setup,
}
with open(os.path.join(out, "timing.json"), "w") as f:
    json.dump(timing, f, indent=1)
print(json.dumps(timing))
