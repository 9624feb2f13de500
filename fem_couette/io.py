"""Output of a solution: DIR/solution.xdmf (+ .h5), DIR/results.json, DIR/omega.png.

Everything is written into a fresh sibling folder first and renamed onto DIR only when complete, so that
DIR holds either the previous good result or the new complete one, never a half-written mix.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import re
import shutil
import time
import uuid
from pathlib import Path

import numpy as np

from ._backend import JIT_OPTIONS, MPI, dolfinx, ufl
from .rheology import MuI
from .scene import derived_numbers
from .weakform import radius, strain_rate_squared


INERTIAL_NUMBER_CAP = 100.0


def output_fields(sol) -> list[dolfinx.fem.Function]:
    """Omega, u_theta, |gamma_dot|, I, mu, eta and P as P1 Functions (XDMF wants the mesh's degree).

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


def results(sol) -> dict:
    """The results.json record: resolved scene, convergence, cost and the quantities of interest."""
    stages = sol.continuation.stages
    qoi = {k: v for k, v in sol.qoi.items() if not k.startswith("_")}
    comm = sol.omega.function_space.mesh.comm
    return {
        "scene": sol.scene.to_dict(),
        "derived": derived_numbers(sol.scene),
        "converged": sol.converged,
        "newton_iterations": {
            "total": sum(s.iterations for s in stages),
            "per_stage": [s.iterations for s in stages],
            "stages": [{"regularisation": s.eps, "converged": s.converged, "iterations": s.iterations,
                        "reason": s.reason, "residuals": s.residuals} for s in stages],
            "centripetal_fixed_point": sol.fixed_point_iterations,
        },
        "band_guide": sol.band_guide,
        "dofs": sol.dofs,
        "cells": sol.section.mesh.topology.index_map(2).size_global,
        "mpi_processes": comm.size,
        "wall_time": dict(vars(sol.timings)),
        "qoi": qoi,
        "versions": {"dolfinx": dolfinx.__version__, "fem_couette": __import__("fem_couette").__version__},
    }


def _json_default(value):
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"not JSON serialisable: {value!r}")


def write_json(path: Path, data: dict) -> None:
    def clean(v):
        if isinstance(v, float) and not math.isfinite(v):
            return None
        if isinstance(v, dict):
            return {k: clean(x) for k, x in v.items()}
        if isinstance(v, list | tuple):
            return [clean(x) for x in v]
        return v
    path.write_text(json.dumps(clean(data), indent=2, default=_json_default) + "\n")


@contextlib.contextmanager
def atomic_directory(directory: Path, comm):
    """Yield a fresh sibling folder; on success it replaces ``directory``, on any error it is removed."""
    directory = Path(directory).absolute()
    tmp = comm.bcast(directory.parent / f".{directory.name}.partial-{uuid.uuid4().hex[:8]}" if comm.rank == 0 else None)
    created = directory.parent  # the outermost parent folder this call creates, removed again on failure
    while not created.parent.exists():
        created = created.parent
    created = None if created.exists() else created
    try:
        if comm.rank == 0:
            tmp.mkdir(parents=True)
        comm.barrier()
        yield tmp
        comm.barrier()
        if comm.rank == 0:
            replace_directory(tmp, directory)
        comm.barrier()
    except BaseException:
        if comm.rank == 0 and tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
        if comm.rank == 0 and created is not None and created.exists():
            shutil.rmtree(created, ignore_errors=True)
        raise


def write_fields(sol, path: Path) -> None:
    """solution.xdmf (+ .h5): mesh, facet tags and the P1 output fields (collective)."""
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


def write_picture(sol, path: Path) -> None:
    """omega.png (collective sampling; drawn on rank 0 only: the sampled grid is the same on every rank)."""
    from .analysis import picture_grid
    from .plots import omega_map

    r, z, field = picture_grid(sol.omega, sol.scene)
    if sol.omega.function_space.mesh.comm.rank == 0:
        omega_map(r, z, field, sol.scene, path, contours=sol.qoi["band_contours"].values())


def write_solution(sol, directory: Path) -> Path:
    """Write all outputs to ``directory`` atomically (collective in MPI)."""
    t0 = time.perf_counter()
    comm = sol.omega.function_space.mesh.comm
    with atomic_directory(directory, comm) as tmp:
        write_fields(sol, tmp / "solution.xdmf")
        write_picture(sol, tmp / "omega.png")
        sol.timings.output = comm.allreduce(time.perf_counter() - t0, op=MPI.MAX)
        if comm.rank == 0:
            write_json(tmp / "results.json", results(sol))
    return Path(directory).absolute()


def replace_directory(new: Path, target: Path) -> None:
    """Put the complete folder ``new`` at ``target``; a previous ``target`` is removed only afterwards."""
    if target.exists():
        old = target.parent / f".{target.name}.old-{uuid.uuid4().hex[:8]}"
        os.replace(target, old)
        os.replace(new, target)
        shutil.rmtree(old, ignore_errors=True)
    else:
        os.replace(new, target)
