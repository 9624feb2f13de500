"""The graded mesh's band guides: given paths are refined to band_size, a second guide does not outlive its mesh,
and a computed guide follows both bands of the two-band regime, where the expected guide (a dome) misses them;
the computed guide's solve is Newton's start on the guided mesh."""

import hashlib
from pathlib import Path

import numpy as np
import pytest
from conftest import coarse_scene

import fem_couette
from fem_couette._backend import dolfinx
from fem_couette.discretisation.mesh import build_mesh, graded_mesh, guide_path
from fem_couette.discretisation.sampling import PointSampler
from fem_couette.model.scene import replace
from fem_couette.output.files import results
from fem_couette.solvers.steady import build_section
from fem_couette.studies.convergence import refined

PAPER_CLOSED = Path(__file__).resolve().parents[1] / "demos/scenes/paper_closed.toml"


def cell_sizes(section):
    """Each cell's diameter (its longest edge), as a DG0 Function."""
    mesh = section.mesh
    size = dolfinx.fem.Function(dolfinx.fem.functionspace(mesh, ("DG", 0)))
    size.x.array[:] = mesh.h(2, np.arange(len(size.x.array), dtype=np.int32))
    return size


def size_at(section, points):
    return PointSampler(section.mesh, np.asarray(points))(cell_sizes(section))


def node_hash(section):
    return hashlib.sha256(section.mesh.geometry.x.tobytes()).hexdigest()


def test_guide_path_is_equally_spaced_in_arc_length():
    # a straight line with uneven points: the resampled points are exactly equidistant on it
    t = np.array([0.0, 0.05, 0.1, 0.7, 1.0])
    r, z = guide_path(0.02 + 0.03 * t, 0.01 + 0.04 * t, points=11)
    assert np.allclose(r, 0.02 + 0.03 * np.linspace(0, 1, 11), rtol=0, atol=1e-16)
    assert np.allclose(z, 0.01 + 0.04 * np.linspace(0, 1, 11), rtol=0, atol=1e-16)
    # a finely drawn quarter circle: the points stay on it, with equal chords, from end to end
    angle = np.linspace(0, np.pi / 2, 4001) ** 1.5 / (np.pi / 2) ** 0.5
    r, z = guide_path(np.cos(angle), np.sin(angle), points=15)
    assert (r[0], z[0], r[-1], z[-1]) == pytest.approx((1, 0, 0, 1), abs=1e-15)
    assert np.max(np.abs(np.hypot(r, z) - 1)) < 1e-6
    chords = np.hypot(np.diff(r), np.diff(z))
    assert np.ptp(chords) < 1e-6 * chords.mean()


@pytest.fixture(scope="module")
def lines():
    scene = coarse_scene(**{"mesh.band_size": 2.0})
    g = scene.geometry
    vertical = (np.full(5, 0.3 * g.disc_radius), np.linspace(0, g.fill_height, 5))
    horizontal = (np.linspace(0.3, 1.4, 5) * g.disc_radius, np.full(5, 0.6 * g.fill_height))
    return scene, vertical, horizontal


def test_each_guide_is_refined_to_the_band_size(lines):
    scene, vertical, horizontal = lines
    h_band = scene.mesh.band_size * scene.material.grain_diameter  # 2 d; the far field is 16 d
    # points on each line, away from the disc-edge and surface zones that refine on their own
    on_vertical = np.column_stack([vertical[0][1:-1], vertical[1][1:-1]])
    on_horizontal = np.column_stack([np.linspace(0.5, 1.3, 9) * scene.geometry.disc_radius,
                                     np.full(9, horizontal[1][0])])
    one = graded_mesh(scene, guides=[vertical])
    two = graded_mesh(scene, guides=[vertical, horizontal])
    assert np.max(size_at(one, on_vertical)) <= 1.5 * h_band
    assert np.max(size_at(one, on_horizontal)) > 4 * h_band  # unguided: the far-field size (16 d)
    assert np.max(size_at(two, on_vertical)) <= 1.5 * h_band
    assert np.max(size_at(two, on_horizontal)) <= 1.5 * h_band


def test_a_second_guide_does_not_outlive_its_mesh(lines):
    """The second guide's parser variables (band2_r, band2_z) must be gone when the next default mesh is made
    (gmsh.clear() clears them; gmsh.parser.getNames() is empty after it)."""
    scene, vertical, horizontal = lines
    before = node_hash(build_mesh(scene))
    graded_mesh(scene, guides=[vertical, horizontal])
    assert node_hash(build_mesh(scene)) == before


@pytest.mark.parametrize("guides", [[], [(np.zeros(1), np.zeros(1))], [(np.zeros(3), np.zeros(3))] * 3])
def test_bad_guides_are_refused(lines, guides):
    with pytest.raises(ValueError, match="one or two band guides"):
        graded_mesh(lines[0], guides=guides or [(np.zeros(100), np.zeros(100))])


def test_a_computed_guide_follows_both_bands_of_the_two_band_regime():
    """paper_closed (H/R_s = 0.722, between the regimes) on meshes 4x coarser than the paper's sizes, its guide
    solve 2x coarser still: the mesh is at the band size along both computed bands, the expected dome is not."""
    scene = replace(refined(fem_couette.load_scene(PAPER_CLOSED), -2),
                    **{"mesh.band_guide": "computed", "mesh.guide_coarsening": 2.0})
    d, h_band = scene.material.grain_diameter, scene.mesh.band_size * scene.material.grain_diameter
    section, first = build_section(scene)
    assert first.qoi["regime"] == "intermediate"
    cells = [s.mesh.topology.index_map(2).size_global for s in (first.section, section)]
    assert cells[0] < 0.5 * cells[1]  # the guide's mesh is twice as coarse
    expected = build_mesh(replace(scene, **{"mesh.band_guide": "expected"}))
    Rs = scene.geometry.disc_radius
    worst_expected = 0.0
    for name in ("lower", "upper"):
        contour = first.qoi["band_contours"][name]
        points = np.column_stack([contour["r/R_s"], contour["z/R_s"]]) * Rs
        points = points[np.hypot(points[:, 0] - Rs, points[:, 1]) > 30 * d]  # beyond the disc-edge zone
        assert len(points) > 10
        assert np.max(size_at(section, points)) <= 1.5 * h_band, name
        worst_expected = max(worst_expected, np.max(size_at(expected, points)))
    assert worst_expected > 2 * h_band


def test_the_computed_guide_solve_is_the_start_and_its_cost_is_the_mesh_cost():
    scene = replace(fem_couette.load_scene(PAPER_CLOSED),
                    **{"mesh.size": 32.0, "mesh.disc_edge_size": 2.0, "mesh.band_size": 12.0, "mesh.surface_size": 16.0,
                       "mesh.band_guide": "computed", "mesh.guide_coarsening": 1.5})
    logged = []
    sol = fem_couette.solve(scene, log=logged.append)
    assert sol.band_guide["dofs"] < sol.dofs and sol.band_guide["newton_iterations"] > 0
    assert sol.timings.mesh >= sol.band_guide["wall_s"]
    assert sum(line.startswith("band guide: 2 contour(s)") for line in logged) == 1
    assert results(sol)["band_guide"] == sol.band_guide
    # Newton's first residual on the same mesh: from the guide's field, against from rest
    cold = fem_couette.solve(replace(scene, **{"mesh.band_guide": "expected"}), section=sol.section)
    assert cold.band_guide is None
    first_residual = sol.continuation.stages[0].residuals[0]
    assert first_residual < 0.1 * cold.continuation.stages[0].residuals[0]
    assert sol.qoi["precession"] == pytest.approx(cold.qoi["precession"], abs=1e-6)


def test_a_flow_without_a_band_keeps_the_expected_guide():
    """Rigid rotation (disc, ring and wall at Omega_0): no contour, so the mesh is the expected-guide mesh."""
    omega0 = 0.16
    scene = coarse_scene(**{"drive.ring_angular_velocity": omega0, "drive.wall_angular_velocity": omega0,
                            "mesh.band_guide": "computed"})
    section, first = build_section(scene)
    assert all(not c["r/R_s"] for c in first.qoi["band_contours"].values())
    assert node_hash(section) == node_hash(build_mesh(replace(scene, **{"mesh.band_guide": "expected"})))


def test_the_coarse_level_of_the_error_bars_follows_the_fine_bands():
    """paper_closed (computed guide) at twice its sizes: the error bars' coarse level is refined along
    the fine solve's two bands (at twice the band size), solves no guide of its own, and the 4 eps solve reuses
    that mesh; an expected-guide scene gets no guided section."""
    from fem_couette.solvers.steady import band_guides, guided_section
    from fem_couette.studies.error_bars import COARSENING, coarsened, estimate

    scene = replace(refined(fem_couette.load_scene(PAPER_CLOSED), -1), **{"solver.tolerances": {},
                                                                       "solver.error_estimate": "two-level"})
    assert scene.mesh.band_guide == "computed"
    sol = fem_couette.solve(scene)
    guides = band_guides(sol)
    assert len(guides) == 2 and sol.qoi["regime"] == "intermediate"
    d = scene.material.grain_diameter
    assert all(np.allclose(c, np.round(c / (0.1 * d)) * 0.1 * d, rtol=0, atol=1e-12 * d) for g in guides for c in g)
    coarse_scene_ = coarsened(scene, COARSENING)
    section = guided_section(coarse_scene_, sol.section.mesh.comm, sol)
    Rs, h_band = scene.geometry.disc_radius, coarse_scene_.mesh.band_size * d
    for name in ("lower", "upper"):
        contour = sol.qoi["band_contours"][name]
        points = np.column_stack([contour["r/R_s"], contour["z/R_s"]]) * Rs
        points = points[np.hypot(points[:, 0] - Rs, points[:, 1]) > 30 * d]
        assert np.max(size_at(section, points)) <= 1.5 * h_band, name
    bars = estimate(sol)
    topology = section.mesh.topology
    topology.create_entities(1)
    p2_dofs = topology.index_map(0).size_global + topology.index_map(1).size_global
    assert bars.coarse_dofs == p2_dofs  # the estimate solved on this very mesh (P2: vertices and edges)
    assert guided_section(replace(coarse_scene_, **{"mesh.band_guide": "expected"}), sol.section.mesh.comm, sol) is None
