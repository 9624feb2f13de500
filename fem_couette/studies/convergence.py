"""Mesh-refinement and regularisation convergence studies of the quantities of interest.

Level k divides every mesh size of the scene by 2^k (graded meshes) or multiplies the cell counts by 2^k
(uniform meshes), so that h halves from level to level. For each element degree and quantity q the last three
levels give the observed order and the Richardson extrapolation

    p = log2(|q_{k-2} - q_{k-1}| / |q_{k-1} - q_k|),   q* = q_k + (q_k - q_{k-1}) / (2^p - 1),

with the error estimate |q* - q_k| for the finest solve (and, with four levels or more, the change of q*
between successive triples for q* itself). Where the differences change sign or do not shrink the levels
are not in the asymptotic range: no order is claimed and the error estimate is max |q_k - q_{k-1}|.
Field errors (L2 and H1 in the measure r dr dz) are taken against the finest solve of the highest degree,
interpolating across the non-matching meshes.
"""

from __future__ import annotations

import csv
import math
import time
from dataclasses import dataclass, field

import numpy as np

from fem_couette._backend import JIT_OPTIONS, MPI, dolfinx, ufl
from fem_couette.analysis.quantities import Quantities, text
from fem_couette.model.scene import ERROR_BAR_QUANTITIES, Scene, replace, scale_mesh_sizes
from fem_couette.output import folders
from fem_couette.output.plots import adapted_meshes, convergence_plot
from fem_couette.solvers.steady import solve
from fem_couette.studies.adaptive import adaptive

QUANTITIES = ERROR_BAR_QUANTITIES  # studied: the quantities that carry error bars


def _values(qoi: dict, scene: Scene) -> dict:
    """The studied QUANTITIES of a solve, read from the one record (analysis.quantities)."""
    record = Quantities.from_qoi(qoi, scene)
    return {name: getattr(record, name) for name in QUANTITIES}


def refined(scene: Scene, level: int) -> Scene:
    """The scene with h divided by 2^level."""
    if scene.mesh.kind == "uniform":
        return replace(scene, **{"mesh.cells": [n * 2**level for n in scene.mesh.cells]})
    return scale_mesh_sizes(scene, 2.0**-level)


def richardson(values: list[float | None]) -> dict:
    """Observed order, extrapolated value and error estimates from a sequence on meshes halving h.

    Only the levels from the last one that lacks the quantity (None: e.g. no axis band on that mesh) up to the
    finest count: a quantity the finest solve does not have has no value and no estimate, rather than a
    coarse level's value passed off as the finest one."""
    v = []
    for x in reversed(values):
        if x is None or not math.isfinite(x):
            break
        v.insert(0, x)
    out = {"order": None, "extrapolated": v[-1] if v else None, "error_finest": None, "error_extrapolated": None,
           "asymptotic": False}
    if len(v) < 2:
        return out
    out["error_finest"] = abs(v[-1] - v[-2])
    if len(v) < 3:
        return out

    def triple(a, b, c):
        d1, d2 = b - a, c - b
        if d1 == 0 or d2 == 0 or d1 * d2 < 0 or abs(d2) >= abs(d1):
            return None
        p = math.log2(abs(d1) / abs(d2))
        return p, c + d2 / (2**p - 1)

    last = triple(*v[-3:])
    if last is None:
        out["error_finest"] = max(abs(v[-1] - v[-2]), abs(v[-2] - v[-3]))
        return out
    p, extrapolated = last
    out.update(order=p, extrapolated=extrapolated, error_finest=abs(extrapolated - v[-1]), asymptotic=True)
    previous = triple(*v[-4:-1]) if len(v) >= 4 else None
    out["error_extrapolated"] = abs(extrapolated - previous[1]) if previous else abs(extrapolated - v[-1])
    return out


def field_errors(coarse: dolfinx.fem.Function, fine: dolfinx.fem.Function, quadrature_degree: int) -> dict:
    """||Omega_coarse - Omega_fine|| in L2 and H1 (measure r dr dz), the coarse field interpolated onto the
    fine mesh's space (non-matching meshes)."""
    V = fine.function_space
    mesh = V.mesh
    n_cells = mesh.topology.index_map(mesh.topology.dim).size_local
    cells = np.arange(n_cells, dtype=np.int32)
    transferred = dolfinx.fem.Function(V)
    data = dolfinx.fem.create_interpolation_data(V, coarse.function_space, cells, padding=1e-10)
    transferred.interpolate_nonmatching(coarse, cells, data)
    r = ufl.SpatialCoordinate(mesh)[0]
    dx = ufl.Measure("dx", domain=mesh, metadata={"quadrature_degree": quadrature_degree})
    e = transferred - fine
    out = {}
    for name, form in (("L2", e**2 * r * dx), ("H1_semi", ufl.inner(ufl.grad(e), ufl.grad(e)) * r * dx)):
        out[name] = math.sqrt(max(mesh.comm.allreduce(dolfinx.fem.assemble_scalar(dolfinx.fem.form(form, jit_options=JIT_OPTIONS)),
                                                      op=MPI.SUM), 0.0))
    return out


@dataclass
class Study:
    """A convergence study: a row per solve, the Richardson estimates, the reference values, the
    regularisation sweep and the adapted meshes."""
    scene: Scene
    rows: list[dict] = field(default_factory=list)
    richardson: dict = field(default_factory=dict)  # degree -> quantity -> richardson()
    reference: dict = field(default_factory=dict)  # quantity -> {value, error, source}
    regularisation: list[dict] = field(default_factory=list)
    adapted_sections: list = field(default_factory=list)  # the meshes of the adaptive loop

    def to_dict(self) -> dict:
        """convergence.json."""
        return {"scene": self.scene.to_dict(), "rows": self.rows,
                "richardson": {str(k): v for k, v in self.richardson.items()},
                "reference": self.reference, "regularisation": self.regularisation}


def run(scene: Scene, degrees=(1, 2), levels: int = 3, regularisations=(), comm=MPI.COMM_WORLD, log=None,
        adaptive_steps: int = 0) -> Study:
    """Solve each degree on ``levels`` meshes (and each regularisation size on the finest mesh of the last
    degree); with ``adaptive_steps``, also the adaptive loop (fem_couette.adapt) of the last degree from the
    coarsest mesh. Return the rows, the Richardson estimates, the reference values and the field errors
    (the reference comes from the h-refinement of the last degree, never from the adaptive meshes)."""

    study = Study(scene)
    finest = {}
    solutions = {}
    for degree in degrees:
        for level in range(levels):
            s = refined(replace(scene, **{"solver.degree": degree}), level)
            t0 = time.perf_counter()
            sol = solve(s, comm)
            row = {"method": "h", "degree": degree, "level": level, "mesh_size/d": s.mesh.size, "dofs": sol.dofs,
                   "wall_s": comm.allreduce(time.perf_counter() - t0, op=MPI.MAX),
                   "newton_iterations": sol.continuation.iterations, "regime": sol.qoi["regime"],
                   **_values(sol.qoi, scene)}
            study.rows.append(row)
            solutions[(degree, level)] = sol
            if log:
                log(f"P{degree} level {level}: {sol.dofs} dofs, {row['wall_s']:.1f} s, omega_p = {text(row['precession'], '.5f')}")
        study.richardson[degree] = {name: richardson([r[name] for r in study.rows
                                                      if r["degree"] == degree and r["method"] == "h"])
                                    for name in QUANTITIES}
        finest[degree] = solutions[(degree, levels - 1)]

    best = degrees[-1]
    if adaptive_steps:

        result = adaptive(replace(scene, **{"solver.degree": best}), adaptive_steps, comm=comm, log=log)
        for step, record in enumerate(result.steps):
            study.rows.append({"method": "adaptive", "degree": best, "level": step, "dofs": record.dofs,
                               "cells": record.cells, "estimate": record.estimate, "wall_s": record.wall_s,
                               "newton_iterations": record.newton_iterations, "regime": record.qoi["regime"],
                               **_values(record.qoi, scene)})
        study.adapted_sections = result.sections
        solutions[("adaptive", best)] = result.solution
    for name in QUANTITIES:
        rich = study.richardson[best][name]
        study.reference[name] = {"value": rich["extrapolated"],
                                 "error": rich["error_extrapolated"] if rich["asymptotic"] else rich["error_finest"],
                                 "source": f"P{best} Richardson" if rich["asymptotic"] else f"P{best} finest solve"}
    reference_field = finest[best].omega
    for row in study.rows:
        for name in QUANTITIES:
            ref = study.reference[name]["value"]
            row[f"{name}_error"] = abs(row[name] - ref) if row[name] is not None and ref is not None else None
        if row["method"] == "adaptive":
            if row["level"] == adaptive_steps:
                row.update({f"field_{k}": v for k, v in field_errors(solutions[("adaptive", best)].omega,
                                                                     reference_field, 2 * best + 2).items()})
            continue
        sol = solutions[(row["degree"], row["level"])]
        if sol is not finest[best]:
            row.update({f"field_{k}": v for k, v in field_errors(sol.omega, reference_field,
                                                                 2 * best + 2).items()})

    finest_scene = refined(replace(scene, **{"solver.degree": best}), levels - 1)
    for eps in regularisations:
        sol = solve(replace(finest_scene, **{"physics.regularisation_size": eps,
                                             "solver.regularisation_start": max(eps, scene.solver.regularisation_start)}),
                    comm)
        study.regularisation.append({"regularisation_size": eps, "newton_iterations": sol.continuation.iterations,
                                     **_values(sol.qoi, scene)})
        if log:
            log(f"regularisation {eps:g} Omega_0: omega_p = {text(sol.qoi['precession'], '.5f')}")
    if study.regularisation:
        smallest = study.regularisation[-1]
        for row in study.regularisation:
            for name in QUANTITIES:
                a, b = row[name], smallest[name]
                row[f"{name}_change"] = abs(a - b) if a is not None and b is not None else None
    return study


def parse_range(text: str) -> list[float]:
    """"1e-2:1e-6" -> [1e-2, 1e-3, ..., 1e-6] (decades); "1e-2,1e-4" -> as listed."""
    if ":" in text:
        a, b = (float(t) for t in text.split(":"))
        n = round(abs(math.log10(a / b)))
        return list(np.logspace(math.log10(a), math.log10(b), n + 1))
    return [float(t) for t in text.split(",") if t]


CONVERGENCE_FILES = folders.OUTPUTS["converge"]


def write(study: Study, directory, comm=MPI.COMM_WORLD, force: bool = False) -> None:
    """DIR/convergence.json, convergence.csv (one row per solve), convergence.png and, after an adaptive loop,
    adapted_meshes.png; staged and committed with convergence.json last (fem_couette.folders). ``directory``:
    a path or an open folders.OutputFolder."""


    with folders.result_folder(directory, comm, force=force, names=CONVERGENCE_FILES) as folder:
        stage = folder.stage()
        if comm.rank == 0:
            keys = sorted({k for row in study.rows for k in row}, key=lambda k: (k not in study.rows[0], k))
            with open(stage / "convergence.csv", "w", newline="") as f:
                writer = csv.DictWriter(f, fieldnames=keys)
                writer.writeheader()
                writer.writerows(study.rows)
            convergence_plot(study.rows, study.reference, QUANTITIES, stage / "convergence.png")
        if study.adapted_sections:
            adapted_meshes(study.adapted_sections, stage / "adapted_meshes.png", scene=study.scene)
        if comm.rank == 0:
            record = study.to_dict()
            record["files"] = folders.describe(stage, [n for n in CONVERGENCE_FILES if n != "convergence.json"])
            folders.write_json(stage / "convergence.json", record)
        folder.commit(stage, "convergence.json")
