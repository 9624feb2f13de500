"""Error indicators of a field on the radial section, Doerfler marking, and refinement by edge bisection.

The indicator is Zienkiewicz-Zhu recovery: the strain rate r grad(Omega_h) against its L2 projection onto
continuous fields, weighted to estimate the L2 error of Omega (an energy-norm indicator does not work here, see
``indicator``). Cells are marked by Doerfler's bulk criterion (the fewest cells holding a fraction theta of
sum eta_K^2) and refined by edge bisection (Plaza); the boundaries are re-tagged by position.
"""

from __future__ import annotations

import math

import numpy as np

from fem_couette._backend import JIT_OPTIONS, MPI, dolfinx, ufl
from fem_couette.discretisation.mesh import SectionMesh, tag_boundaries


def recovered_gradient(omega: dolfinx.fem.Function, quadrature_degree: int) -> dolfinx.fem.Function:
    """G(grad Omega_h): the L2 projection of the discontinuous gradient onto continuous vector fields of the
    same degree (measure r dr dz)."""
    V = omega.function_space
    mesh = V.mesh
    W = dolfinx.fem.functionspace(mesh, ("Lagrange", V.element.basix_element.degree, (2,)))
    G, v = ufl.TrialFunction(W), ufl.TestFunction(W)
    r = ufl.SpatialCoordinate(mesh)[0]
    # r + h keeps the mass matrix regular at the axis, where the measure r dr dz vanishes
    weight = r + ufl.CellDiameter(mesh)
    dx = ufl.Measure("dx", domain=mesh, metadata={"quadrature_degree": quadrature_degree})
    problem = dolfinx.fem.petsc.LinearProblem(
        ufl.inner(G, v) * weight * dx, ufl.inner(ufl.grad(omega), v) * weight * dx,
        petsc_options_prefix=f"fem_couette_recovery_{id(omega)}_",
        petsc_options={"ksp_type": "cg", "pc_type": "jacobi", "ksp_rtol": 1e-10}, jit_options=JIT_OPTIONS)
    return problem.solve()


def indicator(omega: dolfinx.fem.Function, section: SectionMesh, quadrature_degree: int) -> dolfinx.fem.Function:
    """eta_K^2 = h_K^2 int_K |grad Omega_h - G(grad Omega_h)|^2 r^3 dr dz per cell (a DG0 Function).

    The recovered (Zienkiewicz-Zhu) error of the strain rate r grad(Omega) in the measure r dr dz, times h_K:
    an estimate of the L2 error of Omega. Not the energy norm: the bottom velocity jumps at (R_s, 0), so
    |grad Omega| ~ Omega_0 / distance there, Omega is not in H1, and the gradient error of the corner cell is
    O(1) at every h; an energy indicator then marks only the corner and never decreases."""
    mesh = section.mesh
    D = dolfinx.fem.functionspace(mesh, ("DG", 0))
    v = ufl.TestFunction(D)
    r = ufl.SpatialCoordinate(mesh)[0]
    e = ufl.grad(omega) - recovered_gradient(omega, quadrature_degree)
    h = ufl.CellDiameter(mesh)
    dx = ufl.Measure("dx", domain=mesh, metadata={"quadrature_degree": quadrature_degree})
    estimate = dolfinx.fem.Function(D, name="indicator")
    vector = dolfinx.fem.assemble_vector(dolfinx.fem.form(h**2 * ufl.inner(e, e) * r**3 * v * dx,
                                                                 jit_options=JIT_OPTIONS))
    vector.scatter_reverse(dolfinx.la.InsertMode.add)
    estimate.x.array[:] = vector.array
    estimate.x.scatter_forward()
    return estimate


def total(estimate: dolfinx.fem.Function) -> float:
    """sqrt(sum_K eta_K^2) over the owned cells of all ranks."""
    mesh = estimate.function_space.mesh
    n = mesh.topology.index_map(mesh.topology.dim).size_local
    return math.sqrt(mesh.comm.allreduce(float(estimate.x.array[:n].sum()), op=MPI.SUM))


def doerfler(estimate: dolfinx.fem.Function, fraction: float) -> np.ndarray:
    """Owned cells with eta_K^2 >= t, t the largest threshold whose marked cells hold ``fraction`` of the
    total (bisection on t with global sums, so that every rank marks by the same threshold)."""
    mesh = estimate.function_space.mesh
    comm = mesh.comm
    values = estimate.x.array[: mesh.topology.index_map(mesh.topology.dim).size_local]
    goal = fraction * comm.allreduce(float(values.sum()), op=MPI.SUM)
    lo, hi = 0.0, comm.allreduce(float(values.max(initial=0.0)), op=MPI.MAX)
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if comm.allreduce(float(values[values >= mid].sum()), op=MPI.SUM) >= goal:
            lo = mid
        else:
            hi = mid
    return np.flatnonzero(values >= lo).astype(np.int32)


def refine(section: SectionMesh, cells: np.ndarray, disc_radius: float, outer_radius: float,
           fill_height: float, inner_radius: float = 0.0) -> SectionMesh:
    """Bisect the edges of ``cells`` (and what conformity needs); boundaries re-tagged by position."""
    mesh = section.mesh
    mesh.topology.create_connectivity(2, 1)
    edges = dolfinx.mesh.compute_incident_entities(mesh.topology, cells, 2, 1)
    fine, _, _ = dolfinx.mesh.refine(mesh, edges)
    return SectionMesh(fine, tag_boundaries(fine, disc_radius, outer_radius, fill_height, inner_radius),
                       dict(section.boundaries))
