"""Files of a solution: DIR/solution.xdmf (+ .h5), DIR/results.json, DIR/omega.png; of a spin-up also
DIR/spinup.xdmf (a time series) and DIR/history.csv.

Written under the rule of :mod:`fem_couette.output.folders`: staged inside DIR, then moved into place file by
file, results.json last, so that DIR holds the previous result or the new complete one and never loses a file
that fem-couette did not write.
"""

from __future__ import annotations

import copy
import csv
import re
import time
import xml.etree.ElementTree as ET
from collections.abc import Callable
from pathlib import Path

import basix.ufl
import numpy as np
from scipy.spatial import cKDTree

from fem_couette._backend import JIT_OPTIONS, MPI, dolfinx, ufl
from fem_couette._version import __version__
from fem_couette.analysis.qoi import picture_grid
from fem_couette.analysis.quantities import SCHEMA_VERSION, UNITS
from fem_couette.model.forms import radius, strain_rate_squared
from fem_couette.model.rheology import MuI
from fem_couette.model.scene import derived_numbers
from fem_couette.output import folders
from fem_couette.output.folders import write_json
from fem_couette.output.painter import draw_omega_map
from fem_couette.output.plots import omega_spec
from fem_couette.solvers.transient import HISTORY_KEYS

INERTIAL_NUMBER_CAP = 100.0


def output_fields(sol) -> list[dolfinx.fem.Function]:
    """Omega, u_theta, |gamma_dot|, I, mu, eta and P as P1 Functions (XDMF wants the mesh's degree); with the
    non-local model also the fluidity g and g_loc, mu being that model's |gamma_dot| / g.

    I -> infinity at the free surface (P = 0): it is written capped at INERTIAL_NUMBER_CAP, beyond which
    mu(I) is within 0.3 % of mu_2, so that a colour map stays readable.
    """
    mesh = sol.omega.function_space.mesh
    V1 = dolfinx.fem.functionspace(mesh, ("Lagrange", 1))
    law = MuI.from_material(sol.scene.material)
    r = radius(mesh)
    rate = ufl.sqrt(strain_rate_squared(sol.omega, r))
    pressure = sol.pressure
    floored = ufl.max_value(pressure, 1e-300)  # mu and I at P = 0 and |gamma_dot| = 0 would be 0/0
    expressions = {
        "Omega": sol.omega,
        "u_theta": r * sol.omega,
        "strain_rate": rate,
        "inertial_number": ufl.min_value(law.inertial_number(rate, floored), INERTIAL_NUMBER_CAP),
        "mu": law.friction(rate, floored),
        "eta": sol.viscosity,
        "pressure": pressure,
    }
    if sol.fields:  # the non-local model: its own stress ratio mu = |gamma_dot| / g, the fluidity g and g_loc
        expressions["mu"] = sol.fields["friction"]
        expressions |= {name: sol.fields[name] for name in ("fluidity", "local_fluidity")}
    fields = []
    for name, expr in expressions.items():
        f = dolfinx.fem.Function(V1, name=name)
        f.interpolate(dolfinx.fem.Expression(expr, V1.element.interpolation_points, jit_options=JIT_OPTIONS))
        fields.append(f)
    return fields


def declare_precision(xdmf: Path) -> None:
    """Add the byte sizes DOLFINx leaves out of the XDMF <DataItem>s.

    Xdmf's default Float precision is 4 bytes: without Precision="8" ParaView (5.11) reads the float64
    datasets as float32 (Omega_0 = 0.16 came back as 0.1599999964). Geometry and functions are float64,
    topologies int64, mesh-tag values int32.
    """
    def declare(match):
        attributes, dataset = match.group(1), match.group(2)
        if "Precision=" not in attributes:
            if dataset.startswith(f"{xdmf.stem}.h5:/MeshTags/") and dataset.endswith("/Values"):
                attributes = attributes.replace(' NumberType="Int"', "") + ' NumberType="Int" Precision="4"'
            elif 'NumberType="Int"' in attributes:
                attributes += ' Precision="8"'
            else:
                attributes += ' NumberType="Float" Precision="8"'
        return f"<DataItem{attributes}>{dataset}</DataItem>"

    xdmf.write_text(re.sub(r"<DataItem([^>]*)>([^<]*)</DataItem>", declare, xdmf.read_text()))


XINCLUDE = "https://www.w3.org/2001/XInclude"


def one_dataset(xdmf: Path) -> None:
    """Rewrite a solution.xdmf of DOLFINx (a mesh grid, the boundaries grid, one temporal collection per
    function) as the grid "solution", the mesh with every field as an Attribute, and the grid "boundaries": so
    ParaView opens the fields as one dataset (a Calculator sees Omega and the pressure at once). The data in
    the .h5 are untouched."""
    ET.register_namespace("xi", XINCLUDE)
    tree = ET.parse(xdmf)
    domain = tree.getroot().find("Domain")
    solution = domain.find("Grid[@Name='mesh']")
    solution.set("Name", "solution")
    for collection in domain.findall("Grid[@CollectionType='Temporal']"):
        solution.extend(copy.deepcopy(a) for a in collection.iter("Attribute"))
        domain.remove(collection)
    ET.indent(tree)
    xdmf.write_text('<?xml version="1.0"?>\n<!DOCTYPE Xdmf SYSTEM "Xdmf.dtd" []>\n'
                    + ET.tostring(tree.getroot(), "unicode") + "\n")


def results(sol) -> dict:
    """The results.json record (schema SCHEMA_VERSION): the resolved scene, derived numbers, ``converged``,
    ``quantities`` (the one flat record) with their ``units``, ``error_bars`` (studies.error_bars: each
    quantity's value, error and its parts, or None), ``tolerance_steps`` (meshes of a --tolerance solve), the counts (Newton iterations per stage,
    factorisations, dofs, cells, processes), ``wall_time`` in seconds per phase (``total``: the process's start-up, the
    meshes before the last of a --tolerance solve, the solve, its error bars and its output), the detailed ``qoi`` and the versions. The writer adds ``files``."""
    stages = sol.continuation.stages
    qoi = {k: v for k, v in sol.qoi.items() if not k.startswith("_")}
    comm = sol.omega.function_space.mesh.comm
    wall_time = dict(vars(sol.timings))
    wall_time["total"] = (sol.timings.startup + sol.timings.earlier_steps + sol.timings.total + sol.timings.error_bars
                          + sol.timings.output)
    return {
        "schema_version": SCHEMA_VERSION,
        "scene": sol.scene.to_dict(),
        "derived": derived_numbers(sol.scene),
        "converged": sol.converged,
        "quantities": sol.quantities.row(),
        "error_bars": sol.error_bars.row() if sol.error_bars is not None else None,
        "tolerance_steps": sol.tolerance_steps,
        "units": {**UNITS, "wall_time": "s", "torques in qoi": "N m", "lengths in qoi": "R_s"},
        "newton_iterations": {
            "total": sum(s.iterations for s in stages),
            "per_stage": [s.iterations for s in stages],
            "stages": [{"regularisation": s.eps, "converged": s.converged, "iterations": s.iterations,
                        "reason": s.reason, "method": s.method, "residuals": s.residuals} for s in stages],
            "centripetal_fixed_point": sol.counts.centripetal_fixed_point,
            "numeric_factorisations": sol.counts.numeric_factorisations,
        },
        "band_guide": sol.band_guide,
        "dofs": sol.dofs,
        "cells": sol.section.mesh.topology.index_map(2).size_global,
        "mpi_processes": comm.size,
        "wall_time": wall_time,
        "qoi": qoi,
        "versions": {"dolfinx": dolfinx.__version__, "fem_couette": __version__},
    }


def write_fields(sol, path: Path) -> None:
    """solution.xdmf (+ .h5): one grid "solution" with the P1 output fields, and the facet tags (grid
    "boundaries"), collective."""
    comm = sol.omega.function_space.mesh.comm
    fields = output_fields(sol)
    with dolfinx.io.XDMFFile(comm, path, "w") as xdmf:
        xdmf.write_mesh(sol.section.mesh)
        sol.section.mesh.topology.create_connectivity(1, 2)
        xdmf.write_meshtags(sol.section.facet_tags, sol.section.mesh.geometry)
        for f in fields:
            xdmf.write_function(f)
    if comm.rank == 0:
        declare_precision(path)
        one_dataset(path)


def write_picture(sol, path: Path, painted: Callable[[], bytes | None] | None = None) -> None:
    """omega.png (collective sampling; drawn on rank 0 only: the sampled grid is the same on every rank).
    ``painted``: returns the picture's PNG drawn by an output.painter.Painter (None: draw it here)."""
    comm = sol.omega.function_space.mesh.comm
    png = painted() if painted is not None and comm.rank == 0 else None
    if comm.bcast(png is not None, root=0):
        if comm.rank == 0:
            with open(path, "wb") as f:
                f.write(png)
        return
    spec = picture_spec(sol)
    if comm.rank == 0:
        draw_omega_map(spec, path)


def picture_spec(sol) -> dict:
    """What omega.png of ``sol`` shows (output.plots.omega_spec), for an output.painter.Painter; collective."""
    r, z, field = picture_grid(sol.omega, sol.scene)
    return omega_spec(r, z, field, sol.scene, sol.qoi["band_contours"].values())


RESULT_FILES = folders.OUTPUTS["solve"]
SOLUTION_FILES = RESULT_FILES[:-1]


def write_solution(sol, directory, force: bool = False, painted: Callable[[], bytes | None] | None = None) -> Path:
    """Write all outputs to ``directory`` (a path, or an open folders.OutputFolder), collective in MPI.
    results.json lists the files beside it with their sizes and SHA-256 (folders.describe). ``painted``: the
    picture drawn elsewhere (write_picture)."""
    t0 = time.perf_counter()
    comm = sol.omega.function_space.mesh.comm
    with folders.result_folder(directory, comm, force=force, names=RESULT_FILES) as folder:
        stage = folder.stage()
        write_fields(sol, stage / "solution.xdmf")
        write_picture(sol, stage / "omega.png", painted)
        save_field(sol, stage / "omega.npz")
        sol.timings.output = comm.allreduce(time.perf_counter() - t0, op=MPI.MAX)
        if comm.rank == 0:
            record = results(sol)
            record["files"] = folders.describe(stage, SOLUTION_FILES)
            write_json(stage / "results.json", record)
        folder.commit(stage, "results.json")
    return folder.path


def save_field(sol, path: Path) -> None:
    """omega.npz: the P1 mesh (points, cells) and Omega at its dofs (dof_points, omega, degree), gathered on
    rank 0 (collective). Enough to rebuild the exact field on any number of processes (load_field): a sweep
    restarts its chain from it, and ``fem-couette solve --initial DIR`` starts Newton from it."""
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


class FieldSeries:
    """A time series of Omega as P1 fields in one XDMF file (a spin-up's DIR/spinup.xdmf), collective."""

    def __init__(self, path: Path, mesh):
        self.path = Path(path)
        self.frame = dolfinx.fem.Function(dolfinx.fem.functionspace(mesh, ("Lagrange", 1)), name="Omega")
        self.file = dolfinx.io.XDMFFile(mesh.comm, self.path, "w")
        self.file.write_mesh(mesh)

    def write(self, omega, t: float) -> None:
        """A frame: ``omega`` interpolated onto P1, at time ``t``."""
        self.frame.interpolate(omega)
        self.file.write_function(self.frame, t)

    def close(self) -> None:
        """Close the file and declare its float precision (declare_precision)."""
        self.file.close()
        if self.frame.function_space.mesh.comm.rank == 0:
            declare_precision(self.path)


def write_spinup(result, stage: Path) -> None:
    """The final fields (solution.xdmf, omega.png), DIR/history.csv (one row per accepted step) and
    results.json with ``converged`` = steady and the spin-up's summary, into ``stage`` (collective)."""
    sol = result.solution
    comm = sol.omega.function_space.mesh.comm
    write_fields(sol, stage / "solution.xdmf")
    write_picture(sol, stage / "omega.png")
    if comm.rank == 0:
        with open(stage / "history.csv", "w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=HISTORY_KEYS)
            writer.writeheader()
            writer.writerows(result.history)
        record = results(sol)
        record["converged"] = result.steady
        record["spinup"] = result.summary()
        record["files"] = folders.describe(stage, [n for n in folders.OUTPUTS["spinup"] if n != "results.json"])
        write_json(stage / "results.json", record)
