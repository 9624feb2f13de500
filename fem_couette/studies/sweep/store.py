"""The store of a sweep, OUT/cases/KEY/: a case's record and row, its fields (omega.npz, from which a
later run restarts the chain), written whole (output.folders.place) and read back."""

from __future__ import annotations

import json
import math
from pathlib import Path

import basix.ufl
import numpy as np
from scipy.spatial import cKDTree

from fem_couette._backend import MPI, dolfinx, ufl
from fem_couette.model.scene import Scene
from fem_couette.output import files as io
from fem_couette.output import folders
from fem_couette.studies.sweep.plan import Case

# The columns of sweep.csv, after "index" and the swept keys; sweep.json's rows carry them with "values".
ROW_KEYS = ("height_ratio", "converged", "warm", "newton_iterations", "wall_s", "precession", "regime",
            "surface_centre", "surface_width", "axis_centre", "axis_width", "torque", "torque_normalised",
            "torque_boundary", "omega_top", "dofs", "stages", "warm_fallback", "final_reason", "key", "from",
            "case_dir", "diagnosis")


FIELD_FILES = ("solution.xdmf", "solution.h5", "results.json", "omega.npz", "case.json")


def _plain(value):
    """JSON's view of a value (non-finite floats -> None, numpy scalars -> Python), so that a row read back
    from case.json equals the row in memory."""
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    return value


def make_record(scene: Scene, key: str, start: str | None, sol=None, wall: float = math.nan,
            diagnosis: str | None = None) -> dict:
    """case.json: everything of a case that does not depend on the sweep it is part of."""
    g = scene.geometry
    record = {"key": key, "warm": start is not None, "from": start, "height_ratio": g.fill_height / g.disc_radius,
              "converged": False, "newton_iterations": None, "wall_s": wall, "diagnosis": diagnosis}
    if sol is not None:
        q, stages = sol.qoi, sol.continuation.stages
        target = scene.physics.regularisation_size * abs(scene.drive.disc_angular_velocity)
        surface, axis, torque = q["surface_band"] or {}, q["axis_band"] or {}, q["torque"]
        record.update(
            converged=sol.converged, newton_iterations=sol.continuation.iterations,
            precession=q["precession"], regime=q["regime"], omega_top=q["omega_top"],
            surface_centre=surface.get("centre/R_s"), surface_width=surface.get("width/R_s"),
            axis_centre=axis.get("centre/R_s"), axis_width=axis.get("width/R_s"),
            torque=torque["reaction"], torque_normalised=torque["reaction/(2 pi mu_s P_bottom R_s^3)"],
            torque_boundary=torque["boundary"], dofs=sol.dofs, stages=len(stages),
            warm_fallback=start is not None and any(s.eps > target * (1 + 1e-9) for s in stages),
            final_reason=stages[-1].reason if stages else None)
    record["scene"] = scene.to_dict()
    return _plain(record)


def make_row(case: Case, record: dict, stored: bool = True) -> dict:
    """A row of the tables: the case's index and swept values, and its record (case_dir relative to OUT,
    None for a failure that was not stored)."""
    row = {"index": case.index, "values": dict(case.values)}
    row.update({k: record.get(k) for k in ROW_KEYS})
    row["case_dir"] = f"cases/{record['key']}" if stored else None
    return row


def save_field(sol, path: Path) -> None:
    """omega.npz: the P1 mesh (points, cells) and Omega at its dofs (dof_points, omega, degree), gathered on
    rank 0 (collective). Enough to rebuild the exact field on any number of processes."""

    omega = sol.omega
    V = omega.function_space
    mesh = V.mesh
    owned = V.dofmap.index_map.size_local * V.dofmap.index_map_bs
    n_cells = mesh.topology.index_map(mesh.topology.dim).size_local
    nodes = dolfinx.mesh.entities_to_geometry(mesh, mesh.topology.dim, np.arange(n_cells, dtype=np.int32))
    local = (V.tabulate_dof_coordinates()[:owned, :2], omega.x.array[:owned].copy(),
             mesh.geometry.input_global_indices[nodes], mesh.geometry.x[nodes][:, :, :2])
    gathered = mesh.comm.gather(local, root=0)
    if mesh.comm.rank != 0:
        return
    dof_points, values, ids, x = (np.concatenate([g[k] for g in gathered]) for k in range(4))
    _, first, inverse = np.unique(ids.ravel(), return_index=True, return_inverse=True)
    np.savez(path, degree=sol.scene.solver.degree, points=x.reshape(-1, 2)[first],
             cells=inverse.reshape(ids.shape).astype(np.int64), dof_points=dof_points, omega=values)


def load_field(path: Path, comm):
    """The Omega saved by save_field, rebuilt on ``comm`` (collective); None if it cannot be read."""
    data = None
    if comm.rank == 0:
        try:
            with np.load(path) as f:
                data = {k: f[k] for k in ("degree", "points", "cells", "dof_points", "omega")}
            if data["cells"].ndim != 2 or data["cells"].shape[1] != 3:
                data = None
        except (OSError, ValueError, KeyError):
            data = None
    data = comm.bcast(data, root=0)
    if data is None:
        return None


    element = ufl.Mesh(basix.ufl.element("Lagrange", "triangle", 1, shape=(2,)))
    cells = data["cells"] if comm.rank == 0 else np.empty((0, 3), dtype=np.int64)
    points = data["points"] if comm.rank == 0 else np.empty((0, 2))
    mesh = dolfinx.mesh.create_mesh(comm, cells, element, points)
    V = dolfinx.fem.functionspace(mesh, ("Lagrange", int(data["degree"])))
    field = dolfinx.fem.Function(V, name="Omega")
    distance, nearest = cKDTree(data["dof_points"]).query(V.tabulate_dof_coordinates()[:, :2])
    scale = float(np.abs(data["points"]).max())
    if not comm.allreduce(bool(distance.max(initial=0.0) <= 1e-9 * scale), op=MPI.LAND):
        return None
    field.x.array[:] = data["omega"][nearest]
    return field


def store_case(out: Path, record: dict, sol, comm) -> None:
    """OUT/cases/KEY/: the fields, results.json and omega.npz of a solution, and case.json (its row, written
    last: a case is stored when its case.json is). Staged beside it and renamed into place whole, or
    committed file by file into a folder of that key that is already there (folders.place)."""

    cases = out / "cases"
    stage = comm.bcast(folders.new_stage(cases) if comm.rank == 0 else None, root=0)
    try:
        if sol is not None:
            io.write_fields(sol, stage / "solution.xdmf")
            save_field(sol, stage / "omega.npz")
            if comm.rank == 0:
                result = io.results(sol)
                result["files"] = folders.describe(stage, ("solution.xdmf", "solution.h5"))
                io.write_json(stage / "results.json", result)
        if comm.rank == 0:
            names = [n for n in FIELD_FILES if n != "case.json"]
            io.write_json(stage / "case.json", {**record, "files": folders.describe(stage, names)})
            folders.place(stage, cases / record["key"], "case.json", lambda name: name in FIELD_FILES)
        comm.barrier()
    finally:
        if comm.rank == 0:
            folders.remove_stage(stage)  # gone already when placed


def stored_record(out: Path, key: str, comm) -> dict | None:
    """The record of a stored case, or None (read on rank 0, the same on every rank)."""
    record = None
    if comm.rank == 0:
        try:
            record = json.loads((out / "cases" / key / "case.json").read_text())
        except (OSError, ValueError):
            record = None
        if not isinstance(record, dict) or record.get("key") != key:
            record = None
    return comm.bcast(record, root=0)
