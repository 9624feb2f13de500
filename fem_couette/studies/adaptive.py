"""The adaptive loop: solve, estimate (discretisation.indicators: Zienkiewicz-Zhu recovery of the strain
rate), mark by Doerfler's criterion, refine by edge bisection, and solve again from the previous solution
interpolated onto the new mesh (mesh sequencing, discretisation.transfer)."""

from __future__ import annotations

import time
from dataclasses import dataclass, field

from fem_couette._backend import MPI
from fem_couette.analysis.quantities import text
from fem_couette.discretisation.indicators import doerfler, indicator, refine, total
from fem_couette.discretisation.mesh import SectionMesh
from fem_couette.solvers.steady import solve


@dataclass
class AdaptiveStep:
    """One step of the adaptive loop: its size, error estimate, cost and quantities of interest."""
    dofs: int
    cells: int
    estimate: float
    newton_iterations: int
    wall_s: float
    qoi: dict


@dataclass
class AdaptiveResult:
    """Every step of the adaptive loop, its meshes and the last solution."""
    steps: list[AdaptiveStep] = field(default_factory=list)
    sections: list[SectionMesh] = field(default_factory=list)
    solution: object = None  # the last Solution


def adaptive(scene, steps: int = 4, fraction: float = 0.8, comm=MPI.COMM_WORLD, log=None) -> AdaptiveResult:
    """Solve on the scene's mesh, then ``steps`` times: estimate, mark (Doerfler ``fraction``), refine, and
    solve again starting from the previous solution (mesh sequencing)."""

    g = scene.geometry
    result = AdaptiveResult()
    section, previous = None, None
    for step in range(steps + 1):
        t0 = time.perf_counter()
        sol = solve(scene, comm, initial=previous, section=section, log=log)
        estimate = indicator(sol.omega, sol.section, scene.quadrature_degree)
        wall = comm.allreduce(time.perf_counter() - t0, op=MPI.MAX)
        mesh = sol.section.mesh
        n_cells = mesh.topology.index_map(2).size_global
        record = AdaptiveStep(sol.dofs, n_cells, total(estimate), sol.continuation.iterations, wall, sol.qoi)
        result.steps.append(record)
        result.sections.append(sol.section)
        result.solution = sol
        if log:
            log(f"adaptive step {step}: {record.dofs} dofs, estimate {record.estimate:.3e}, "
                f"{record.newton_iterations} Newton iterations, {wall:.1f} s, omega_p = {text(sol.qoi['precession'], '.5f')}")
        if step == steps:
            break
        section = refine(sol.section, doerfler(estimate, fraction), g.disc_radius, g.outer_radius, g.fill_height,
                         g.inner_radius)
        previous = sol.omega
    return result
