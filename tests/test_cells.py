"""Cells other than Jop's: an inner cylinder, any wall moving, a frictionless bottom, a confining pressure
without gravity, a mesh of your own. Each against a known answer.

The annular shear test of Henann & Kamrin (demos/scenes/annular_shear.toml) is z-independent and has the closed
form of the local mu(I) law (torque balance: mu(r) = mu_i (R_i / r)^2; flow where mu > mu_s, i.e. r < r_c =
R_i sqrt(mu_i / mu_s); r |dOmega/dr| = I(mu) sqrt(P/rho_s) / d, I(mu) = I_0 (mu - mu_s) / (mu_2 - mu)):

    Omega(r) = I_0 sqrt(P/rho_s) / (2 d) [ (mu_2 - mu_s)/mu_2 ln((mu_2 - mu_s)/(mu_2 - mu)) - mu_s/mu_2 ln(mu/mu_s) ]

for r < r_c and 0 beyond, with the torque 2 pi R_i^2 mu_i P H on the inner cylinder. The scene gives the wall's
rate; mu_i is the root of Omega(R_i; mu_i) = that rate.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import brentq

import fem_couette
from fem_couette import cli
from fem_couette.discretisation.mesh import write_graded_msh
from fem_couette.discretisation.sampling import evaluate
from fem_couette.model.scene import SceneError, replace

ROOT = Path(__file__).resolve().parents[1]
SCENES = ROOT / "demos" / "scenes"
MPIEXEC = Path(sys.executable).parent / "mpiexec"
ANNULAR = SCENES / "annular_shear.toml"


def _annulus():
    scene = fem_couette.load_scene(ANNULAR)
    m, g = scene.material, scene.geometry
    pressure, wall = scene.physics.surface_pressure, scene.drive.inner_wall_angular_velocity

    def exact(r, mu_i):
        mu = np.minimum(mu_i * (g.inner_radius / r) ** 2, mu_i)
        prefactor = m.I_0 * math.sqrt(pressure / m.grain_density) / (2 * m.grain_diameter)
        value = prefactor * ((m.mu_2 - m.mu_s) / m.mu_2 * np.log((m.mu_2 - m.mu_s) / (m.mu_2 - mu))
                             - m.mu_s / m.mu_2 * np.log(mu / m.mu_s))
        return np.where(mu > m.mu_s, value, 0.0)

    mu_i = brentq(lambda mu: float(exact(np.array([g.inner_radius]), mu)[0]) - wall, m.mu_s * (1 + 1e-12),
                  0.999 * m.mu_2, xtol=1e-15)
    return {"scene": scene, "exact": lambda r: exact(r, mu_i), "mu_i": mu_i, "wall": wall,
            "edge": g.inner_radius * math.sqrt(mu_i / m.mu_s),
            "torque": 2 * math.pi * g.inner_radius**2 * mu_i * pressure * g.fill_height}


ANNULUS = _annulus()


@pytest.fixture(scope="module")
def annular_solves():
    """P1 and P2 on the scene's uniform mesh (200 cells across) and on 100 and 400."""
    return {(degree, n): fem_couette.solve(replace(ANNULUS["scene"], **{"solver.degree": degree,
                                                                        "mesh.cells": [n, 2]}))
            for degree in (1, 2) for n in (100, 200, 400)}


def _profile(sol, z_fraction=0.5, points=4001):
    g = sol.scene.geometry
    r = np.linspace(g.inner_radius, g.outer_radius, points)
    return r, evaluate(sol.omega, np.column_stack([r, np.full_like(r, z_fraction * g.fill_height)]))


@pytest.mark.parametrize("degree", [1, 2])
def test_annular_profile_converges_to_the_closed_form(annular_solves, degree):
    """max |Omega - exact| / Omega_i falls under refinement (P1 at second order) and is small at the scene's mesh."""
    errors = {}
    for n in (100, 200, 400):
        r, values = _profile(annular_solves[(degree, n)])
        errors[n] = float(np.max(np.abs(values - ANNULUS["exact"](r)))) / ANNULUS["wall"]
    print(f"P{degree} max |Omega - exact| / Omega_i:", errors)
    assert errors[400] < errors[200] < errors[100]
    assert errors[200] < {1: 0.05, 2: 0.01}[degree]
    if degree == 1:
        order = math.log2(errors[100] / errors[200]), math.log2(errors[200] / errors[400])
        assert min(order) > 1.5, order


@pytest.mark.parametrize("degree", [1, 2])
def test_annular_band_edge_and_torque(annular_solves, degree):
    """The band edge r_c where mu = mu_s (the first point where Omega < 1e-4 Omega_i; Omega ~ (r_c - r)^2 puts
    that threshold a little inside), and the torque on the inner cylinder, both measures."""
    sol = annular_solves[(degree, 200)]
    r, values = _profile(sol)
    edge = r[np.argmax(values < 1e-4 * ANNULUS["wall"])]
    radius = sol.scene.geometry.inner_radius
    assert abs(edge - ANNULUS["edge"]) < 2e-3 * radius, (edge, ANNULUS["edge"])
    q = sol.quantities
    assert q.torque_inner_wall == q.torque  # the driving wall of a frictionless bottom is the inner cylinder
    assert abs(q.torque_inner_wall / ANNULUS["torque"] - 1) < 1e-4
    assert abs(q.torque_boundary / ANNULUS["torque"] - 1) < {1: 5e-3, 2: 1e-4}[degree]
    # the outer cylinder holds what the inner one drives (a frictionless bottom takes no torque)
    assert abs(q.torque_wall + q.torque_inner_wall) < 1e-6 * abs(q.torque_inner_wall)


def test_annular_flow_is_z_independent(annular_solves):
    """The exact flow does not depend on z; the discrete one only by less than its error against the closed
    form, and less on the finer mesh."""
    variation, error = {}, {}
    for n in (200, 400):
        sol = annular_solves[(2, n)]
        r, middle = _profile(sol, 0.5)
        variation[n] = max(float(np.max(np.abs(_profile(sol, f)[1] - middle))) for f in (0.0, 0.25, 0.75, 1.0))
        error[n] = float(np.max(np.abs(middle - ANNULUS["exact"](r))))
    assert variation[400] < variation[200] and variation[200] < error[200], (variation, error)


def _cli(*args, cwd, mpi=0):
    command = [sys.executable, "-m", "fem_couette", *map(str, args)]
    if mpi:
        command = [str(MPIEXEC), "-n", str(mpi), *command]
    return subprocess.run(command, cwd=cwd, capture_output=True, text=True, timeout=600)


@pytest.mark.skipif(not MPIEXEC.exists(), reason="the venv has no mpiexec (the mpich wheel provides it)")
def test_annular_scene_through_the_command_line_serial_and_parallel(tmp_path):
    """fem-couette solve annular_shear.toml, serial and mpiexec -n 2: the closed-form torque, and the same
    quantities to 1e-8."""
    records = []
    for processes in (1, 2):
        done = _cli("solve", ANNULAR, "--out", tmp_path / f"n{processes}", "--quiet", cwd=tmp_path, mpi=processes)
        assert done.returncode == 0, done.stderr
        records.append(json.loads((tmp_path / f"n{processes}" / "results.json").read_text())["quantities"])
    serial, parallel = records
    assert abs(serial["torque_inner_wall"] / ANNULUS["torque"] - 1) < 1e-4
    for key, value in serial.items():
        if isinstance(value, float):
            assert math.isclose(value, parallel[key], rel_tol=1e-8, abs_tol=1e-14), key
        else:
            assert value == parallel[key], key


def test_frictionless_bottom_turns_with_the_only_moving_wall():
    """No inner cylinder, a frictionless bottom and the outer wall turning: nothing holds the grains back, so the
    steady flow is the rigid rotation Omega = Omega_wall, exactly (under gravity, with the hydrostatic P)."""
    scene = fem_couette.load_scene(None, {"geometry.bottom": "frictionless", "drive.disc_angular_velocity": 0.0,
                                          "drive.wall_angular_velocity": 0.2, "mesh.kind": "uniform",
                                          "mesh.cells": [16, 8], "solver.degree": 2})
    sol = fem_couette.solve(scene)
    assert np.max(np.abs(sol.omega.x.array - 0.2)) < 1e-12
    assert sol.quantities.precession is None or abs(sol.quantities.precession) < 1e-12
    assert abs(sol.quantities.torque) < 1e-9 * _torque_scale(scene)


def _torque_scale(scene):
    """The wall's torque at yield under the mean hydrostatic pressure: 2 pi R_o^2 H mu_s phi rho_s g H / 2."""
    m, g = scene.material, scene.geometry
    return math.pi * g.outer_radius**2 * g.fill_height**2 * m.mu_s * m.volume_fraction * m.grain_density * 9.81


def test_rigid_rotation_of_the_whole_fenistein_cell():
    """Every wall of the Fenistein cell at one rate (disc, ring, inner and outer cylinder): Omega = const, exactly,
    and no torque on any wall."""
    scene = fem_couette.load_scene(SCENES / "fenistein2004.toml", {
        "drive.disc_angular_velocity": 0.16, "drive.inner_wall_angular_velocity": 0.16,
        "mesh.size": 16.0, "mesh.band_size": 8.0, "mesh.surface_size": 8.0, "mesh.disc_edge_size": 2.0})
    sol = fem_couette.solve(scene)
    assert np.max(np.abs(sol.omega.x.array - 0.16)) < 1e-12
    q = sol.quantities
    assert q.surface_centre is None  # no band without two rigid zones
    for torque in (q.torque, q.torque_ring, q.torque_wall, q.torque_inner_wall):
        assert abs(torque) < 1e-9 * _torque_scale(scene)


@pytest.mark.parametrize("scene_file", ["paper_open", "fenistein2004", "annular_shear"])
def test_torques_balance(scene_file):
    """The free surface takes no torque, so the reaction torques of all walls sum to zero (to Newton's
    tolerance): the corner nodes' mean velocity splits each corner's share between its two walls."""
    changes = {} if scene_file == "annular_shear" else {"mesh.size": 16.0, "mesh.band_size": 8.0,
                                                        "mesh.surface_size": 8.0, "mesh.disc_edge_size": 2.0,
                                                        "solver.degree": 1}
    sol = fem_couette.solve(fem_couette.load_scene(SCENES / f"{scene_file}.toml", changes))
    each = sol.qoi["torques"]
    largest = max(abs(t) for t in each.values())
    assert largest > 0 and abs(sum(each.values())) < 1e-6 * largest, each


def test_fenistein_cell_band_and_regime():
    """The Fenistein cell at H = 30 mm: the band reaches the surface between the cylinders, near the experiments'
    law (R_s - R_c)/R_s = (H/R_s)^(5/2) (within 0.05 R_s on this coarse mesh); there is no axis to precess."""
    scene = fem_couette.load_scene(SCENES / "fenistein2004.toml", {
        "mesh.size": 16.0, "mesh.band_size": 8.0, "mesh.surface_size": 8.0, "mesh.disc_edge_size": 2.0,
        "solver.degree": 1})
    q = fem_couette.solve(scene).quantities
    g = scene.geometry
    assert q.precession is None and q.omega_top is None and q.axis_centre is None and q.regime == "open"
    law = 1 - (g.fill_height / g.disc_radius) ** 2.5
    assert g.inner_radius / g.disc_radius < q.surface_centre < 1 and abs(q.surface_centre - law) < 0.05


def test_a_mesh_file_gives_the_built_in_answers(tmp_path):
    """The built-in graded mesh of the Fenistein cell written as a .msh and read back through mesh.file (relative
    to the scene file): the same quantities to round-off under hydrostatic pressure. With the centripetal
    pressure, whose integration grid follows the band size for a built-in mesh and the median cell for a file,
    the same within that grid's error."""
    coarse = {"mesh.size": 16.0, "mesh.band_size": 8.0, "mesh.surface_size": 8.0, "mesh.disc_edge_size": 2.0,
              "solver.degree": 1}
    base = fem_couette.load_scene(SCENES / "fenistein2004.toml", coarse)
    write_graded_msh(base, tmp_path / "cell.msh")
    scene_file = tmp_path / "scene.toml"
    scene_file.write_text((SCENES / "fenistein2004.toml").read_text().replace(
        '[mesh]\nkind = "graded"', '[mesh]\nkind = "graded"\nfile = "cell.msh"'))
    mine = fem_couette.load_scene(scene_file, {"solver.degree": 1})
    assert mine.mesh.file == str(tmp_path / "cell.msh")
    names = ("surface_centre", "surface_width", "torque", "torque_ring", "torque_wall", "torque_inner_wall")
    for centripetal, tolerance in ((False, 1e-9), (True, 1e-3)):
        a, b = (fem_couette.solve(replace(s, **{"physics.centripetal_pressure": centripetal})).quantities
                for s in (base, mine))
        assert a.regime == b.regime
        for name in names:
            assert math.isclose(getattr(a, name), getattr(b, name), rel_tol=tolerance), (centripetal, name)


def _one_line(done, *needles):
    assert done.returncode == cli.EXIT_INPUT == 2, done.stderr
    lines = done.stderr.splitlines()
    assert len(lines) == 1 and "Traceback" not in done.stderr, done.stderr
    for needle in needles:
        assert needle in lines[0], (needle, lines[0])


@pytest.mark.parametrize("sets, needles", [
    (["geometry.inner_radius=0.09"], ["geometry.inner_radius", "geometry.disc_radius"]),
    (["geometry.disc_radius=0.2"], ["geometry.disc_radius", "geometry.outer_radius"]),
    (["drive.gravity=0"], ["drive.gravity", "surface_pressure"]),
    (["geometry.bottom=rough"], ["geometry.bottom", "frictionless"]),
    (["drive.disc_angular_velocity=0"], ["drive.disc_angular_velocity", "nothing drives"]),
    (["drive.inner_wall_angular_velocity=0.1"], ["drive.inner_wall_angular_velocity", "no inner cylinder"]),
    (["geometry.bottom=frictionless"], ["drive.disc_angular_velocity", "frictionless"]),
    (["geometry.bottom=frictionless", "drive.disc_angular_velocity=0", "drive.ring_angular_velocity=1"],
     ["drive.ring_angular_velocity", "frictionless"]),
])
def test_bad_cells_are_refused(tmp_path, sets, needles):
    done = _cli("solve", SCENES / "paper_open.toml", "--out", tmp_path / "out",
                *[a for s in sets for a in ("--set", s)], cwd=tmp_path)
    _one_line(done, *needles)
    assert not (tmp_path / "out").exists()


def test_a_mesh_file_without_a_group_is_refused(tmp_path):
    """A .geo whose inner cylinder is not named: one line naming the missing physical curve."""
    geo = (ROOT / "meshes" / "split_bottom.geo").read_text().replace('"inner_wall", 6', '"left", 6')
    (tmp_path / "cell.geo").write_text(geo.replace("Ri = {0,", "Ri = {0.065,").replace("Rs = {0.09,", "Rs = {0.085,")
                                       .replace("Ro = {0.135,", "Ro = {0.105,").replace("H = {0.06325,", "H = {0.03,"))
    done = _cli("solve", SCENES / "fenistein2004.toml", "--set", f'mesh.file="{tmp_path / "cell.geo"}"',
                "--out", tmp_path / "out", cwd=tmp_path)
    _one_line(done, "mesh.file", "inner_wall", "left")
    missing = _cli("solve", SCENES / "fenistein2004.toml", "--set", 'mesh.file="nowhere.msh"', "--out",
                   tmp_path / "out2", cwd=tmp_path)
    _one_line(missing, "mesh.file", "not found")


def test_confining_pressure_without_gravity_is_uniform():
    """No gravity and a surcharge: P = p_surface everywhere (the annular scene's pressure)."""
    sol = fem_couette.solve(replace(ANNULUS["scene"], **{"mesh.cells": [50, 2], "solver.degree": 1}))
    from fem_couette.output.files import output_fields

    pressure = next(f for f in output_fields(sol) if f.name == "pressure")
    assert np.allclose(pressure.x.array, sol.scene.physics.surface_pressure, rtol=1e-14, atol=0)
    with pytest.raises(SceneError, match="drive.gravity"):
        replace(ANNULUS["scene"], **{"physics.surface_pressure": 0.0})


def test_the_coulomb_companion_refuses_a_cell_it_does_not_model(tmp_path):
    """Its narrow-band curves end on the axis: a cell with an inner cylinder gets one line, not a wrong answer."""
    done = _cli("coulomb", SCENES / "fenistein2004.toml", "--out", tmp_path / "out", cwd=tmp_path)
    _one_line(done, "geometry.inner_radius", "Coulomb")
    assert not (tmp_path / "out").exists()


def test_the_uniform_geo_is_the_built_in_uniform_mesh():
    """meshes/uniform.geo at its defaults (the annular scene's [200, 2] grid) as mesh.file: the same triangles as
    the built-in uniform mesh, so the same answers to round-off."""
    base = fem_couette.load_scene(ANNULAR, {"solver.degree": 1})
    mine = replace(base, **{"mesh.file": str(ROOT / "meshes" / "uniform.geo")})
    a, b = fem_couette.solve(base).quantities, fem_couette.solve(mine).quantities
    for name in ("torque", "torque_wall"):
        assert math.isclose(getattr(a, name), getattr(b, name), rel_tol=1e-12), name
    # the erf fit of this profile (not an erf) amplifies the round-off of the other node order ~1e4 times
    for name in ("surface_centre", "surface_width"):
        assert math.isclose(getattr(a, name), getattr(b, name), rel_tol=1e-7), name


@pytest.mark.parametrize("geo, inner", [("split_bottom.geo", "axis"), ("uniform.geo", "inner_wall")])
def test_the_built_in_definitions_open_in_gmsh_as_they_are(geo, inner):
    """Each file of meshes/ meshes at its own defaults (as in the Gmsh GUI) and names every boundary group."""
    import gmsh

    if not gmsh.isInitialized():
        gmsh.initialize(interruptible=False)
    gmsh.option.setNumber("General.Terminal", 0)
    gmsh.clear()
    gmsh.onelab.clear()  # the defaults, not the parameters an earlier .geo left in Gmsh's ONELAB database
    try:
        gmsh.open(str(ROOT / "meshes" / geo))
        gmsh.model.mesh.generate(2)
        names = {gmsh.model.getPhysicalName(1, tag) for _, tag in gmsh.model.getPhysicalGroups(1)}
        assert names == {"bottom_disc", "bottom_ring", "wall", "free_surface", inner}
        assert len(gmsh.model.mesh.getElementsByType(2)[0]) > 100
    finally:
        gmsh.clear()


def test_spinup_of_the_fenistein_cell_ends_at_its_steady_flow():
    """From rest, ring and outer cylinder ramped up (the inner cylinder and disc at rest): the spin-up's long-time
    limit is the steady Newton solution, its torques too."""
    from fem_couette.solvers.transient import spinup

    scene = fem_couette.load_scene(SCENES / "fenistein2004.toml", {
        "mesh.size": 16.0, "mesh.band_size": 8.0, "mesh.surface_size": 8.0, "mesh.disc_edge_size": 2.0,
        "solver.degree": 1, "physics.centripetal_pressure": False, "spinup.ramp_time": 0.05})
    result = spinup(scene)
    steady = fem_couette.solve(scene)
    assert result.steady
    assert np.max(np.abs(result.solution.omega.x.array - steady.omega.x.array)) / 0.16 < 1e-5
    for name in ("torque", "torque_wall", "torque_ring", "torque_inner_wall"):
        assert getattr(result.solution.quantities, name) == pytest.approx(getattr(steady.quantities, name), rel=1e-4)
