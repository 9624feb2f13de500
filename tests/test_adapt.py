"""Adaptive refinement, mesh sequencing and the primal-dual Newton."""

import numpy as np
import pytest
from conftest import coarse_scene

import fem_couette
from fem_couette._backend import MPI, dolfinx
from fem_couette.discretisation.indicators import doerfler, indicator, total
from fem_couette.discretisation.mesh import BOUNDARIES, SectionMesh, tag_boundaries
from fem_couette.discretisation.transfer import transfer
from fem_couette.studies.adaptive import adaptive


def _section(n_r, n_z, length=1.0, height=1.0):
    mesh = dolfinx.mesh.create_rectangle(MPI.COMM_WORLD, [np.zeros(2), np.array([length, height])], [n_r, n_z],
                                         dolfinx.mesh.CellType.triangle)
    return SectionMesh(mesh, tag_boundaries(mesh, 0.5 * length, length, height), dict(BOUNDARIES))


@pytest.mark.parametrize("degree", [1, 2])
def test_recovery_indicator_vanishes_on_a_linear_field(degree):
    """The recovered gradient of a linear field is exact, so the indicator is round-off."""
    section = _section(7, 5)
    V = dolfinx.fem.functionspace(section.mesh, ("Lagrange", degree))
    u = dolfinx.fem.Function(V)
    u.interpolate(lambda x: 1 + 2 * x[0] - 3 * x[1])
    assert total(indicator(u, section, 3 * degree)) < 1e-9
    u.interpolate(lambda x: np.sin(3 * x[0]) * x[1] ** 2)  # and it sees a curved one
    assert total(indicator(u, section, 3 * degree)) > 1e-4


@pytest.mark.parametrize("fraction", [0.3, 0.5, 0.8])
def test_doerfler_marks_the_fewest_cells_holding_the_fraction(fraction):
    section = _section(6, 6)
    D = dolfinx.fem.functionspace(section.mesh, ("DG", 0))
    estimate = dolfinx.fem.Function(D)
    n = section.mesh.topology.index_map(2).size_local
    rng = np.random.default_rng(0)
    estimate.x.array[:n] = rng.exponential(size=n) ** 3  # a few cells dominate, as at a singularity
    marked = doerfler(estimate, fraction)
    values = estimate.x.array[:n]
    assert values[marked].sum() >= fraction * values.sum()
    assert values[marked].sum() - values[marked].min() < fraction * values.sum()  # one fewer would not do
    assert values[marked].min() >= np.delete(values, marked).max(initial=0)  # the largest ones


def test_stretched_transfer_is_exact_for_linear_fields():
    """A sweep in H: Omega(r, z) of height H lands on height H' as Omega(r, z H / H')."""
    source = _section(5, 4, 1.5, 0.6)
    target = _section(9, 7, 1.5, 0.8)
    V0 = dolfinx.fem.functionspace(source.mesh, ("Lagrange", 1))
    V1 = dolfinx.fem.functionspace(target.mesh, ("Lagrange", 2))
    u0, u1 = dolfinx.fem.Function(V0), dolfinx.fem.Function(V1)
    u0.interpolate(lambda x: 1 + 2 * x[0] + 3 * x[1] / 0.6)
    transfer(u0, u1)
    exact = dolfinx.fem.Function(V1)
    exact.interpolate(lambda x: 1 + 2 * x[0] + 3 * x[1] / 0.8)
    assert np.max(np.abs(u1.x.array - exact.x.array)) < 1e-12
    assert np.allclose(source.mesh.geometry.x[:, 1].max(), 0.6)  # the source mesh is left as it was


def test_adaptive_loop_reduces_the_estimate_and_refines_the_band():
    scene = coarse_scene(**{"geometry.fill_height": 0.045, "physics.centripetal_pressure": False})
    result = adaptive(scene, steps=3)
    estimates = [s.estimate for s in result.steps]
    assert all(b < a for a, b in zip(estimates, estimates[1:]))
    assert estimates[-1] < 0.3 * estimates[0]
    assert result.steps[-1].dofs > 2 * result.steps[0].dofs
    # the new cells sit at the band (from the disc edge towards the surface), not in the rigid zones
    first, last = result.sections[0].mesh, result.sections[-1].mesh
    def cells_in(mesh, r0, r1):
        n = mesh.topology.index_map(2).size_local
        mid = dolfinx.mesh.compute_midpoints(mesh, 2, np.arange(n, dtype=np.int32))[:, 0] / scene.geometry.disc_radius
        return np.count_nonzero((mid > r0) & (mid < r1))
    band_growth = cells_in(last, 0.7, 1.05) / cells_in(first, 0.7, 1.05)
    rigid_growth = cells_in(last, 0.0, 0.4) / cells_in(first, 0.0, 0.4)
    assert band_growth > 3 and rigid_growth < 1.5
    # mesh sequencing: each later step starts from the previous solution at the target regularisation
    assert all(len(s.qoi) for s in result.steps)
    assert all(s.newton_iterations < result.steps[0].newton_iterations for s in result.steps[1:])


def test_warm_start_and_primal_dual_reach_the_cold_primal_solution():
    scene = coarse_scene(**{"physics.centripetal_pressure": True})
    cold = fem_couette.solve(fem_couette.model.scene.replace(scene, **{"solver.newton": "primal",
                                                                 "solver.continuation_factor": 0.1}))
    dual = fem_couette.solve(scene)
    neighbour = fem_couette.solve(fem_couette.model.scene.replace(
        scene, **{"geometry.fill_height": 0.98 * scene.geometry.fill_height}))
    warm = fem_couette.solve(scene, initial=neighbour.omega)
    for sol in (dual, warm):
        assert np.max(np.abs(sol.omega.x.array - cold.omega.x.array)) < 1e-7 * 0.16
        assert sol.qoi["torque"]["reaction"] == pytest.approx(cold.qoi["torque"]["reaction"], rel=1e-8)
    assert dual.continuation.iterations < cold.continuation.iterations
    assert warm.continuation.iterations < dual.continuation.iterations
    assert warm.continuation.stages[0].eps == pytest.approx(1e-4 * 0.16)  # straight to the target


def test_sampler_finds_points_on_a_boundary_a_few_ulps_outside_the_mesh():
    """Bisection leaves vertices a few ulps inside z = H; points sampled at z = H exactly must still be found
    (they were not with unpadded bounding boxes: the centripetal pressure became NaN on adapted meshes)."""
    from fem_couette.discretisation.sampling import PointSampler

    section = _section(9, 5, 1.5, 0.0525)
    x = section.mesh.geometry.x
    top = np.isclose(x[:, 1], 0.0525)
    x[top, 1] = 0.0525 * (1 - 1e-14)  # a few ulps: what the bisected meshes of paper_open had
    r = np.linspace(0.0, 1.5, 101)
    sampler = PointSampler(section.mesh, np.column_stack([r, np.full_like(r, 0.0525)]))
    assert np.all(sampler.count == 1)
