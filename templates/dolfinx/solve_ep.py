#!/usr/bin/env python3
"""Slow-wave electrophysiology of a case bundle in dolfinx, on any number of MPI ranks.

    mpirun -n 4 python3 solve_ep.py                  # the bundle this script was exported for
    python3 solve_ep.py --t-end 120 --out results/ep # one rank; --help lists every option

The model and discretisation are those of `pipeline solve --physics ep` (SPEC §4.1):
- the two-layer Aliev model, u_s/v_s (smooth muscle) and u_i/v_i (ICC), with the
  parameters of the bundle's parameters.toml [ep];
- P1 on the bundle's tetrahedra; each step the reaction and the layer coupling
  explicitly at the nodes, then implicit diffusion with the consistent mass matrix,
  (M + dt d K) u^{n+1} = M u*, K = ∫ d_scale ∇u·∇w, one solve per layer;
- the reaction multiplier at a node is the volume-weighted mean of its cells'
  reaction_scale; ε_i is the bundle's node field epsilon_i;
- the initial state is rest (u = v = 0); a probe samples the mesh node nearest to
  its point in probes.csv (export.json lists the nodes ours samples, so that both
  solvers sample the same ones when two are equally near).
The linear solves are PETSc's CG with hypre's BoomerAMG, warm-started from u*.

Output, in the layout of ours so that `pipeline compare` reads both:
- <out>/probes.csv: t, us_0…, ui_0… at every output time;
- <out>/ep.xdmf (+ ep.h5): u_s and u_i every --frames-every seconds, for ParaView;
- <out>/summary.json: the run (ranks, seconds per step, options, model, `complete`: both
  files are rewritten every 100 outputs, so a run stopped early keeps them) and each
  probe's upstroke crossings of u_s = 0.5 (`crossings_s`), from which `pipeline
  compare` works out frequency, entrainment and conduction velocity as it does for ours.

Written against dolfinx 0.5 (Debian 12's python3-dolfinx); see README.md for what
changes in newer releases.
"""
import argparse
import json
import os
import sys
import time
import tomllib

import h5py  # Debian: python3-h5py
import numpy as np
import ufl
from mpi4py import MPI
from petsc4py import PETSc

import dolfinx
from dolfinx import fem, io
from dolfinx.fem.petsc import assemble_matrix, assemble_vector

HERE = os.path.dirname(os.path.abspath(__file__))
# what `pipeline export dolfinx` recorded: the bundle (relative to this folder) and
# the nodes our solver samples for the probes
EXPORT = {}
if os.path.exists(os.path.join(HERE, "export.json")):
    with open(os.path.join(HERE, "export.json")) as f:
        EXPORT = json.load(f)
BUNDLE = os.path.normpath(os.path.join(HERE, EXPORT.get("bundle", "bundle")))
THRESHOLD = 0.5  # the upstroke crossing of u_s that times a wave, as ours

comm = MPI.COMM_WORLD
cli = argparse.ArgumentParser(description=__doc__.split("\n")[0],
                              formatter_class=argparse.RawDescriptionHelpFormatter,
                              epilog="example: mpirun -n 2 python3 solve_ep.py --t-end 120")
cli.add_argument("--bundle", default=BUNDLE, help="the case bundle (default: %(default)s)")
cli.add_argument("--t-end", type=float, default=120.0, help="end time, s (default: %(default)s)")
cli.add_argument("--dt", type=float, default=0.1, help="time step, s (default: %(default)s)")
cli.add_argument("--output-every", type=float, default=1.0,
                 help="probe sampling interval, s (default: %(default)s)")
cli.add_argument("--frames-every", type=float, default=10.0,
                 help="u_s and u_i into <out>/ep.xdmf every so many s; 0: none (default: %(default)s)")
cli.add_argument("--rtol", type=float, default=1e-10, help="CG relative tolerance (default: %(default)s)")
cli.add_argument("--out", default=os.path.join(HERE, "results", "ep"),
                 help="results directory (default: %(default)s)")
args = cli.parse_args()


def say(*what):
    if comm.rank == 0:
        print(*what, file=sys.stderr, flush=True)


def fail(why):
    say(f"error: {why}")
    sys.exit(2)


bundle = args.bundle
if not os.path.exists(os.path.join(bundle, "mesh.h5")):
    fail(f"{bundle} has no mesh.h5: give --bundle the bundle directory of a case "
         "(made with the default bundle.heavy_data = \"hdf5\")")
if not (args.dt > 0 and args.t_end > 0 and args.output_every >= args.dt):
    fail("--dt and --t-end must be positive and --output-every at least --dt")
with open(os.path.join(bundle, "parameters.toml"), "rb") as f:
    ep = tomllib.load(f)["ep"]
dt = args.dt

# --- the mesh, read in parallel: each rank gets its part and the original numbering
t_setup = time.perf_counter()
with io.XDMFFile(comm, os.path.join(bundle, "mesh.xdmf"), "r") as f:
    mesh = f.read_mesh(name="mesh")
V = fem.FunctionSpace(mesh, ("Lagrange", 1))
Q = fem.FunctionSpace(mesh, ("DG", 0))

# bundle node index of each local P1 dof: a P1 dof sits on the geometry node of
# the same local vertex of the same cell
node_of_dof = np.empty(V.dofmap.index_map.size_local + V.dofmap.index_map.num_ghosts, dtype=np.int64)
node_of_dof[V.dofmap.list.array] = np.asarray(mesh.geometry.input_global_indices, dtype=np.int64)[mesh.geometry.dofmap.array]
# bundle cell index of each local cell (owned, then ghosts)
cell_of_local = np.asarray(mesh.topology.original_cell_index, dtype=np.int64)


def read_rows(h5, name, rows):
    """Rows `rows` of dataset `name`: one contiguous slice per rank, then picked."""
    if len(rows) == 0:
        return np.empty((0,) + h5[name].shape[1:])
    lo, hi = int(rows.min()), int(rows.max()) + 1
    return np.asarray(h5[name][lo:hi])[rows - lo]


with h5py.File(os.path.join(bundle, "mesh.h5"), "r") as h5:
    eps_i = read_rows(h5, "/mesh/point/epsilon_i", node_of_dof)
    d_scale = read_rows(h5, "/mesh/cell/d_scale", cell_of_local)
    rho_cell = read_rows(h5, "/mesh/cell/reaction_scale", cell_of_local)


def cell_function(values):
    g = fem.Function(Q)
    dofs = np.array([Q.dofmap.cell_dofs(c)[0] for c in range(len(values))], dtype=np.int32)
    g.x.array[dofs] = values
    g.x.scatter_forward()
    return g


ds_fn, rho_fn = cell_function(d_scale), cell_function(rho_cell)
u, w = ufl.TrialFunction(V), ufl.TestFunction(V)

# reaction multiplier per node: Σ_c |c| ρ_c / Σ_c |c| = ∫ρ φ / ∫φ for P1
num = assemble_vector(fem.form(rho_fn * w * ufl.dx))
den = assemble_vector(fem.form(w * ufl.dx))
for vec in (num, den):
    vec.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
    vec.ghostUpdate(addv=PETSc.InsertMode.INSERT, mode=PETSc.ScatterMode.FORWARD)
with num.localForm() as a, den.localForm() as b:
    rho = np.where(b.array > 0, a.array / np.maximum(b.array, 1e-300), 1.0)

M = assemble_matrix(fem.form(u * w * ufl.dx))
M.assemble()


# BoomerAMG settings for 3-D P1 (HMIS coarsening, ext+i interpolation): 80 against
# 122 ms per step with hypre's defaults on the 31.6 k-node colon, the same iterations.
# PETSC_OPTIONS overrides any of them, e.g. PETSC_OPTIONS="-pc_type sor".
opts = PETSc.Options()
for key, value in [("pc_hypre_boomeramg_strong_threshold", 0.5),
                   ("pc_hypre_boomeramg_coarsen_type", "HMIS"),
                   ("pc_hypre_boomeramg_interp_type", "ext+i"),
                   ("pc_hypre_boomeramg_P_max", 4)]:
    if not opts.hasName(key):
        opts.setValue(key, value)


def layer(d):
    """The layer's matrix M + dt d K and its CG + BoomerAMG solver."""
    A = assemble_matrix(fem.form((u * w + dt * d * ds_fn * ufl.inner(ufl.grad(u), ufl.grad(w))) * ufl.dx))
    A.assemble()
    ksp = PETSc.KSP().create(comm)
    ksp.setOperators(A)
    ksp.setType("cg")
    ksp.getPC().setType("hypre")
    ksp.getPC().setHYPREType("boomeramg")
    ksp.setTolerances(rtol=args.rtol, atol=1e-14)
    ksp.setInitialGuessNonzero(True)
    ksp.setFromOptions()
    return A, ksp


(A_s, ksp_s), (A_i, ksp_i) = layer(ep["d_s"]), layer(ep["d_i"])
setup_seconds = comm.allreduce(time.perf_counter() - t_setup, op=MPI.MAX)

# --- probes: the nodes ours samples (export.json, written by `pipeline export`), or
# else the node nearest each probe point (ties broken by the lowest node index)
owned = V.dofmap.index_map.size_local
pts = np.loadtxt(os.path.join(bundle, "probes.csv"), delimiter=",", skiprows=1, ndmin=2)[:, 1:4]
n_probes = len(pts)
same_bundle = os.path.exists(BUNDLE) and os.path.samefile(bundle, BUNDLE) and \
    EXPORT.get("bundle_nodes") == mesh.geometry.index_map().size_global
if same_bundle and len(EXPORT.get("probe_nodes", [])) == n_probes:
    probe_node = np.asarray(EXPORT["probe_nodes"], dtype=np.int64)
else:
    xyz = V.tabulate_dof_coordinates()[:owned]
    probe_node = np.zeros(n_probes, dtype=np.int64)
    for p, x in enumerate(pts):
        d2 = ((xyz - x) ** 2).sum(axis=1)
        k = int(np.argmin(d2)) if owned else -1
        mine = (d2[k], node_of_dof[k]) if owned else (np.inf, np.iinfo(np.int64).max)
        probe_node[p] = min(comm.allgather(mine))[1]
local_dof = {int(v): k for k, v in enumerate(node_of_dof[:owned])}
probe_dof = [(p, local_dof[int(v)]) for p, v in enumerate(probe_node) if int(v) in local_dof]

# --- the time loop
us_f, ui_f = fem.Function(V), fem.Function(V)
b_s, b_i = M.createVecRight(), M.createVecRight()
us, vs, ui, vi = (np.zeros(len(node_of_dof)) for _ in range(4))
us_f.name, ui_f.name = "u_s", "u_i"
frame_every = int(round(args.frames_every / dt)) if args.frames_every > 0 else 0
frames = None
if frame_every:
    if comm.rank == 0:
        os.makedirs(args.out, exist_ok=True)
    comm.barrier()
    frames = io.XDMFFile(comm, os.path.join(args.out, "ep.xdmf"), "w")  # + ep.h5
    frames.write_mesh(mesh)
m = ep
steps = int(round(args.t_end / dt))
every = max(1, int(round(args.output_every / dt)))
rows, crossings, iters = [], {p: [] for p, _ in probe_dof}, [0, 0]
prev = {p: 0.0 for p, _ in probe_dof}
with h5py.File(os.path.join(bundle, "mesh.h5"), "r") as h5:
    s_field = h5["/mesh/point/s"]
    node_s = [float(s_field[int(v)]) for v in probe_node]
probe_s = np.loadtxt(os.path.join(bundle, "probes.csv"), delimiter=",", skiprows=1, ndmin=2)[:, 4]
wall_so_far = [0.0]


def write_results(step, complete):
    """probes.csv and summary.json of the steps so far (collective: every rank calls it)."""
    wall = comm.allreduce(time.perf_counter() - t0, op=MPI.MAX)
    wall_so_far[0] = wall
    all_crossings = {}
    for part in comm.gather(crossings, root=0) or []:
        all_crossings.update(part)
    if comm.rank != 0:
        return
    os.makedirs(args.out, exist_ok=True)
    header = "t," + ",".join(f"us_{j}" for j in range(n_probes)) + "," + \
        ",".join(f"ui_{j}" for j in range(n_probes))
    summary = {
        "complete": complete,
        "solver": f"dolfinx {dolfinx.__version__}, PETSc {'.'.join(map(str, PETSc.Sys.getVersion()))} CG + hypre BoomerAMG",
        "ranks": comm.size,
        "t_reached_s": step * dt,
        "steps": step,
        "nodes": int(mesh.geometry.index_map().size_global),
        "cells": int(mesh.topology.index_map(3).size_global),
        "probes": n_probes,
        "options": {"physics": "ep", "t_end": args.t_end, "dt": dt,
                    "output_every": args.output_every, "frames_every": args.frames_every,
                    "mass": "consistent", "rtol": args.rtol},
        "model": ep,
        "threshold": THRESHOLD,
        "initial_state": "rest: u = v = 0 at every node",
        "wall_seconds": wall,
        "setup_seconds": setup_seconds,
        "seconds_per_step": wall / step,
        "cg_iterations_per_step": {"smc": iters[0] / step, "icc": iters[1] / step},
        "probe_s": [float(s) for s in probe_s],
        "probe_node": [int(v) for v in probe_node],
        "probe_node_s": node_s,
        "crossings_s": [all_crossings.get(p, []) for p in range(n_probes)],
    }
    for name, write in [
        ("probes.csv", lambda f: f.write(header + "\n" + "".join(
            ",".join(repr(float(v)) for v in r) + "\n" for r in rows))),
        ("summary.json", lambda f: json.dump(summary, f, indent=1)),
    ]:
        path = os.path.join(args.out, name)
        with open(path + ".tmp", "w") as f:
            write(f)
        os.replace(path + ".tmp", path)  # never half a file


t0 = time.perf_counter()
for step in range(1, steps + 1):
    fs = m["alpha_s"] * m["d_si"] * (us - ui)
    fi = m["alpha_i"] * m["d_is"] * (us - ui)
    rs = rho * m["k_s"] * us * (us - m["a_s"]) * (1.0 - us)
    ri = rho * m["k_i"] * ui * (ui - m["a_i"]) * (1.0 - ui)
    us, vs, ui, vi = (us + dt * (rs - vs + fs),
                      vs + dt * m["epsilon_s"] * (m["lambda_s"] * (us - m["beta_s"]) - vs),
                      ui + dt * (ri - vi + fi),
                      vi + dt * eps_i * (m["lambda_i"] * (ui - m["beta_i"]) - vi))
    for j, (ksp, f, b, x) in enumerate(((ksp_s, us_f, b_s, us), (ksp_i, ui_f, b_i, ui))):
        f.x.array[:] = x                    # u*, also CG's first guess
        M.mult(f.vector, b)
        ksp.solve(b, f.vector)
        if ksp.getConvergedReason() < 0:
            fail(f"CG did not converge at t = {step * dt:.2f} s (reason {ksp.getConvergedReason()})")
        iters[j] += ksp.getIterationNumber()
        f.x.scatter_forward()
        x[:] = f.x.array
    t = step * dt
    if frames is not None and step % frame_every == 0:
        frames.write_function(us_f, t)
        frames.write_function(ui_f, t)
    for p, k in probe_dof:                 # the crossing rule of ours
        now = us[k]
        if prev[p] < THRESHOLD <= now:
            crossings[p].append(t - dt * (now - THRESHOLD) / (now - prev[p]))
        prev[p] = now
    if step % every == 0:
        local = np.zeros(2 * n_probes)
        for p, k in probe_dof:
            local[p], local[n_probes + p] = us[k], ui[k]
        row = comm.reduce(local, op=MPI.SUM, root=0)
        if comm.rank == 0:
            rows.append([t] + list(row))
        # every 100 outputs the results so far (complete: false), so that a run
        # stopped early keeps what it computed; at the end, complete
        if step % (every * 100) == 0 or step == steps:
            write_results(step, step == steps)
            say(f"solve_ep: t = {t:.1f} of {args.t_end:.1f} s")
if frames is not None:
    frames.close()
say(f"solve_ep: {steps} steps on {comm.size} rank(s), {1e3 * wall_so_far[0] / steps:.2f} ms per step; "
    f"results in {args.out}")
