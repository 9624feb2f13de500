"""Scene: the whole description of one split-bottom Couette computation, read from TOML.

A scene is a tree of dataclasses. Every key has a default, a unit and a meaning, and the checks of its value
stand beside it, in the field's metadata (``key``); ``validate`` runs them all, then the few checks that relate
two keys (RELATIONS). An unknown key is an error, so a typo never silently falls back to a default. Units are
SI; mesh sizes are in grain diameters, regularisation sizes relative to the typical strain rate ``Omega_0``.
The table of keys in the documentation is generated from this module (``key_table``).
"""

from __future__ import annotations

import dataclasses
import math
import re
import tomllib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any


class SceneError(ValueError):
    """A scene value, key or file that cannot be used; the message names it."""


@dataclass(frozen=True)
class Check:
    """A condition on one value, and what to say when it fails (after "KEY = VALUE: ")."""

    ok: Callable[[Any], bool]
    text: str


POSITIVE = Check(lambda v: v > 0 and math.isfinite(v), "must be positive and finite")
NON_NEGATIVE = Check(lambda v: v >= 0 and math.isfinite(v), "must be non-negative and finite")
FINITE = Check(math.isfinite, "must be finite")
AT_LEAST_1 = Check(lambda v: v >= 1, "must be at least 1")


# the quantities that carry error bars (studies.error_bars) and may be given a tolerance
ERROR_BAR_QUANTITIES = ("precession", "surface_centre", "surface_width", "axis_centre", "axis_width", "torque")
TOLERANCES = Check(lambda v: isinstance(v, dict) and all(
    k in ERROR_BAR_QUANTITIES and isinstance(x, int | float) and not isinstance(x, bool) and 0 < x < math.inf
    for k, x in v.items()), "must map quantities (" + ", ".join(ERROR_BAR_QUANTITIES) + ") to positive numbers")


def one_of(*choices: str) -> Check:
    """A check that the value is one of ``choices``."""
    return Check(lambda v: v in choices, f"must be one of {', '.join(choices)}")


def key(default, unit: str, doc: str, *checks: Check):
    """A scene key: its default, its unit ("1" for a pure number, "" for a name or a switch), what it means,
    and the checks of its value (run in order by ``validate``)."""
    metadata = {"unit": unit, "doc": doc, "checks": checks}
    if isinstance(default, list | dict):
        return field(default_factory=lambda: type(default)(default), metadata=metadata)
    return field(default=default, metadata=metadata)


BOTTOMS = ("split", "frictionless")


@dataclass
class Geometry:
    """Radial section [inner_radius, outer_radius] x [0, fill_height]: the axis (inner_radius = 0) or an inner
    cylinder, the outer cylinder (the wall), a free surface on top, and a bottom that is split at disc_radius
    (the disc inside, the ring outside; no-slip) or frictionless (stress-free)."""

    disc_radius: float = key(0.09, "m", "R_s, the radius of the split of the bottom (180 d)", POSITIVE)
    outer_radius: float = key(0.135, "m", "R_o, the outer wall (1.5 R_s: the paper does not state it; "
                              "benchmarks/outer_radius.md shows its influence)", POSITIVE)
    fill_height: float = key(0.06325, "m", "H, the height of the grains (126.5 d, the paper's transition height)",
                             POSITIVE)
    inner_radius: float = key(0.0, "m", "R_i, an inner cylinder (a wall); 0 = none, the axis", NON_NEGATIVE)
    bottom: str = key("split", "", "split (no-slip: the disc r < R_s, the ring r > R_s) or frictionless "
                      "(stress-free: no torque through the bottom)", one_of(*BOTTOMS))


RHEOLOGIES = ("local", "nonlocal")


@dataclass
class Material:
    """Grains and their local mu(I) law, mu(I) = mu_s + (mu_2 - mu_s) / (I_0 / I + 1).

    Defaults: the glass beads of Jop, Forterre & Pouliquen, Nature 441, 727 (2006).
    """

    grain_diameter: float = key(0.5e-3, "m", "d", POSITIVE)
    grain_density: float = key(2450.0, "kg/m^3", "rho_s", POSITIVE)
    volume_fraction: float = key(0.6, "1", "phi", POSITIVE, Check(lambda v: v <= 1, "must be at most 1"))
    mu_s: float = key(math.tan(math.radians(20.9)), "1", "static friction coefficient (tan 20.9 deg)", POSITIVE)
    mu_2: float = key(math.tan(math.radians(32.76)), "1", "limiting friction coefficient at large I "
                      "(tan 32.76 deg)", POSITIVE)
    I_0: float = key(0.279, "1", "inertial number at which mu is half-way from mu_s to mu_2", POSITIVE)
    rheology: str = key("local", "", "local (mu(I)) or nonlocal (the granular fluidity of Kamrin & Koval 2012, "
                        "Henann & Kamrin 2013: docs/model.md)", one_of(*RHEOLOGIES))
    nonlocal_amplitude: float = key(0.48, "1", "A, the non-local amplitude: cooperativity length "
                                    "xi = A d / sqrt(|mu - mu_s|) (glass beads, Henann & Kamrin)", POSITIVE)
    b: float = key(0.0, "1", "the non-local model's local law mu = mu_s + b I; 0 = (mu_2 - mu_s) / I_0, the "
                   "small-I slope of mu(I)", NON_NEGATIVE)


@dataclass
class Drive:
    """Angular velocities of the bottom disc, the bottom ring and the wall, and gravity."""

    disc_angular_velocity: float = key(0.16, "rad/s", "Omega_0, the bottom disc (r < R_s)", FINITE)
    ring_angular_velocity: float = key(0.0, "rad/s", "the bottom ring (r > R_s); Omega_0 for a rigid rotation",
                                       FINITE)
    wall_angular_velocity: float = key(0.0, "rad/s", "the outer wall", FINITE)
    inner_wall_angular_velocity: float = key(0.0, "rad/s", "the inner cylinder (with geometry.inner_radius > 0)",
                                             FINITE)
    gravity: float = key(9.81, "m/s^2", "g", FINITE, Check(lambda v: v >= 0, "must not be negative"))


REGULARISATIONS = ("sqrt", "papanastasiou")


@dataclass
class Physics:
    """Which terms the model carries.

    regularisation: how |gamma_dot| -> 0 is made finite, with size eps = regularisation_size * Omega_0:
      "sqrt":          eta = mu(I) P / sqrt(|gamma_dot|^2 + eps^2); the stress is mu(I) P (1 - eps^2/2|gamma_dot|^2)
                       where |gamma_dot| >> eps, and the rigid zones creep at |gamma_dot| ~ eps.
      "papanastasiou": eta = mu_s P (1 - exp(-|gamma_dot|/eps)) / |gamma_dot| + (mu(I) - mu_s) P / |gamma_dot|;
                       only the yield part is regularised, with an exponentially small error where
                       |gamma_dot| >> eps.
    """

    centripetal_pressure: bool = key(False, "", "add phi rho_s int_0^r Omega^2 r' dr' to the hydrostatic pressure "
                                     "(the paper's flat-surface model)")
    regularisation: str = key("sqrt", "", "how |gamma_dot| -> 0 is made finite: sqrt or papanastasiou",
                              one_of(*REGULARISATIONS))
    regularisation_size: float = key(1e-4, "Omega_0", "eps at the end of the continuation", POSITIVE)
    surface_pressure: float = key(0.0, "Pa", "a surcharge on the free surface; 0 is the paper's stress-free surface",
                                  NON_NEGATIVE)
    fluidity_smoothing: float = key(0.5, "b I_drive", "delta: the non-local model's |mu - mu_s| and (mu - mu_s)^+ "
                                    "are smoothed over mu - mu_s ~ delta (they are only continuous at mu_s); relative "
                                    "to b I_drive, the excess over mu_s of the drive's inertial number I_drive = "
                                    "Omega_0 d / sqrt(P_bottom / rho_s)", POSITIVE)


MESH_KINDS = ("graded", "uniform")
BAND_GUIDES = ("expected", "computed")
NEWTON_KINDS = ("auto", "primal", "primal-dual")
ERROR_ESTIMATES = ("auto", "two-level", "enriched")  # studies.error_bars; "auto": error_estimate()
CELLS = Check(lambda v: len(v) == 2 and min(v) >= 1, "must be two positive integers [n_r, n_z]")


@dataclass
class Mesh:
    """Mesh of the radial section: "graded" (Gmsh, meshes/split_bottom.geo, sizes in grain diameters) or
    "uniform" (a structured grid of cells = [n_r, n_z] rectangles, each cut into two triangles; the paper's
    72 x 72 finite-difference grid is cells = [72, 72])."""

    kind: str = key("graded", "", "graded (Gmsh) or uniform (structured, mesh.cells)", one_of(*MESH_KINDS))
    size: float = key(8.0, "d", "far-field size of a graded mesh", POSITIVE)
    disc_edge_size: float = key(0.5, "d", "size at the disc edge (R_s, 0), where the bottom velocity jumps",
                                POSITIVE)
    disc_edge_zone: float = key(15.0, "d", "radius of the zone around the disc edge", POSITIVE)
    band_size: float = key(3.0, "d", "size along the band", POSITIVE)
    band_zone: float = key(15.0, "d", "half width of the zone around the band", POSITIVE)
    surface_size: float = key(4.0, "d", "size under the free surface", POSITIVE)
    surface_zone: float = key(5.0, "d", "depth of the zone under the free surface", POSITIVE)
    band_guide: str = key("expected", "", "where the band is: expected (a guess from H / R_s: Fenistein's open "
                          "path or a dome) or computed (the band contours, both bands in the two-band regime, of a "
                          "first solve on meshes guide_coarsening times coarser; also Newton's start, its time "
                          "counted as mesh time)", one_of(*BAND_GUIDES))
    guide_coarsening: float = key(4.0, "1", "how much coarser (every size) the first solve of a computed guide is",
                                  Check(lambda v: v >= 1 and math.isfinite(v), "must be finite and at least 1"))
    cells: list[int] = key([72, 72], "", "[n_r, n_z] rectangles of a uniform mesh", CELLS)
    file: str = key("", "", "a mesh of your own: a Gmsh .msh or .geo whose physical groups name the boundaries "
                    "(docs/scenes.md); relative to the scene file; \"\" = the built-in mesh of mesh.kind")


@dataclass
class Solver:
    """Discretisation and Newton continuation (solvers.newton, solvers.steady).

    Newton (PETSc SNES, MUMPS LU) is run for a sequence of regularisation sizes from ``regularisation_start``
    down to physics.regularisation_size; each stage divides the size by a factor that starts at
    ``continuation_factor``, grows when Newton needs at most ``easy_iterations`` and is cut (the stage retried
    from the last converged field) when Newton fails, at most ``max_cuts`` times in a row. Iteration counts of
    each variant: benchmarks/newton.md.
    """

    degree: int = key(2, "", "Lagrange degree 1, 2 or 3", Check(lambda v: v in (1, 2, 3), "must be 1, 2 or 3"))
    fluidity_degree: int = key(0, "", "Lagrange degree of the non-local model's fluidity g (Omega's is degree): "
                               "1, 2 or 3; 0 = degree - 1, at least 1 (a P1 fluidity under P2 Omega converged on "
                               "the paper scenes' graded meshes where a P2 one did not: docs/model.md)",
                               Check(lambda v: v in (0, 1, 2, 3), "must be 0, 1, 2 or 3"))
    quadrature_degree: int = key(0, "", "quadrature degree of the nonlinear forms, fixed; 0 = 3 x degree "
                                 "(benchmarks/quadrature.md)", Check(lambda v: v >= 0, "must be >= 0 (0 = automatic)"))
    regularisation_start: float = key(1.0, "Omega_0", "eps of the first continuation stage (the non-local "
                                      "model's first pseudo-transient stage: at most 1e-2)", POSITIVE)
    start_at_target: bool = key(True, "", "primal-dual Newton first tries the target eps from rest (with the "
                                "budget of two stages), the continuation only if that fails")
    continuation_factor: float = key(1e-4, "1", "first eps ratio between stages",
                                     Check(lambda v: 0 < v < 1, "must lie in (0, 1)"))
    easy_iterations: int = key(4, "", "a stage in at most this many iterations grows the step", AT_LEAST_1)
    max_cuts: int = key(6, "", "step cuts in a row before Newton gives up", Check(lambda v: v >= 0, "must be >= 0"))
    torque_tolerance: float = key(1e-10, "1", "Newton's tolerance on the residual (an out-of-balance torque), "
                                  "relative to mu_s P_bottom R_s^3", POSITIVE)
    newton: str = key("auto", "", "primal-dual (sqrt regularisation only), primal (exact Jacobian, line search), or "
                      "auto (primal-dual where it applies)", one_of(*NEWTON_KINDS))
    max_iterations: int = key(30, "", "Newton iterations per stage", AT_LEAST_1)
    petsc_options: dict[str, Any] = key({}, "", "PETSc options of SNES, KSP, PC and Mat, e.g. {snes_monitor = \"\"}; "
                                        "an unknown one is refused by name")
    error_bars: bool = key(True, "", "estimate each quantity's error (studies.error_bars: a warm solve of degree + 1 "
                           "or on a mesh twice as coarse, as solver.error_estimate says, the tangent in eps, one "
                           "Newton correction) and report it beside the value")
    error_estimate: str = key("auto", "", "how the error bars estimate the mesh and regularisation errors: "
                              "enriched (a warm solve of degree + 1 on the same mesh, the tangent of the solve's "
                              "Newton system in eps: about 1.6x the solve's time; local law, degree 1 or 2), two-level (a warm "
                              "solve on a mesh twice as coarse; non-local: and at 4 eps; about 0.4x, right less often, "
                              "mostly wide), or auto (enriched where it applies, two-level for the steps of --tolerance "
                              "and elsewhere)",
                              one_of(*ERROR_ESTIMATES))
    tolerances: dict[str, float] = key({}, "each quantity's unit", "refine the mesh until each named quantity's estimated error "
                                       "is within its value, e.g. {precession = 1e-3} (--tolerance); names: "
                                       + ", ".join(ERROR_BAR_QUANTITIES), TOLERANCES)
    max_cells: int = key(2_000_000, "", "--tolerance: refine no further than this many cells", AT_LEAST_1)
    time_budget: float = key(600.0, "s", "--tolerance: stop refining when the next mesh would end after this",
                             POSITIVE)


@dataclass
class Spinup:
    """Time-dependent solve from rest (``fem-couette spinup``): the steady terms plus inertia, integrated by
    variable-step BDF2 (solvers.transient)."""

    ramp_time: float = key(0.0, "s", "the disc ramps up linearly over this time; 0 = an impulsive start",
                           NON_NEGATIVE)
    initial_step: float = key(1e-4, "s", "the first time step", POSITIVE)
    max_step: float = key(1.0, "s", "the largest time step", POSITIVE)
    time_tolerance: float = key(1e-3, "Omega_0", "local error per step (root mean square over the free dofs)",
                                POSITIVE)
    steady_tolerance: float = key(1e-4, "1/s", "steady when the relative change rates of Omega and of the torque "
                                  "stay below this for two steps", POSITIVE)
    end_time: float = key(1000.0, "s", "stop (not steady) at this time", POSITIVE)
    max_steps: int = key(5000, "", "stop (not steady) after this many accepted steps", AT_LEAST_1)
    output_every: int = key(5, "", "a frame of spinup.xdmf every this many accepted steps (and the last)",
                            AT_LEAST_1)


@dataclass
class Scene:
    """A whole scene: one dataclass per section, and the name of its default output folder."""
    geometry: Geometry = field(default_factory=Geometry)
    material: Material = field(default_factory=Material)
    drive: Drive = field(default_factory=Drive)
    physics: Physics = field(default_factory=Physics)
    mesh: Mesh = field(default_factory=Mesh)
    solver: Solver = field(default_factory=Solver)
    spinup: Spinup = field(default_factory=Spinup)
    name: str = "scene"

    def to_dict(self) -> dict[str, Any]:
        """Every key and value as nested dicts (TOML's shape), the name included."""
        return dataclasses.asdict(self)

    @property
    def quadrature_degree(self) -> int:
        """The quadrature degree of the nonlinear forms: solver.quadrature_degree, or 3 x degree."""
        return self.solver.quadrature_degree or 3 * self.solver.degree


_SECTION_CLASSES = {
    "geometry": Geometry, "material": Material, "drive": Drive,
    "physics": Physics, "mesh": Mesh, "solver": Solver, "spinup": Spinup,
}


def _fmt(value: Any, limit: int = 60) -> str:
    """A value as TOML spells it (true, not True), on one line and at most ``limit`` characters."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int) and abs(value) >= 10**limit:  # repr() of a 5000-digit int raises
        return f"<integer of about {int(value.bit_length() * math.log10(2)) + 1} digits>"
    text = repr(value)
    return text if len(text) <= limit else text[:limit] + "..."


INT64 = 2**63  # TOML integers are 64-bit


def _number(key: str, value: Any) -> None:
    if isinstance(value, int) and not -INT64 <= value < INT64:
        raise SceneError(f"{key} = {_fmt(value)}: out of the 64-bit range of TOML integers")


def _coerce(key: str, value: Any, default: Any) -> Any:
    """Check that ``value`` has the type of the default; ints are accepted for floats."""
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise SceneError(f"{key} = {_fmt(value)}: expected true or false")
        return value
    if isinstance(default, float):
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise SceneError(f"{key} = {_fmt(value)}: expected a number")
        _number(key, value)
        return float(value)
    if isinstance(default, int):
        if isinstance(value, bool) or not isinstance(value, int):
            raise SceneError(f"{key} = {_fmt(value)}: expected an integer")
        _number(key, value)
        return value
    if isinstance(default, str):
        if not isinstance(value, str):
            raise SceneError(f"{key} = {_fmt(value)}: expected a string")
        return value
    if isinstance(default, list):
        if not isinstance(value, list) or not all(isinstance(v, int) and not isinstance(v, bool) for v in value):
            raise SceneError(f"{key} = {_fmt(value)}: expected a list of integers")
        for v in value:
            _number(key, v)
        return list(value)
    if isinstance(default, dict):  # PETSc options: names to strings, numbers or booleans
        if not isinstance(value, dict):
            raise SceneError(f"{key} = {_fmt(value)}: expected a table")
        for option, v in value.items():
            if not isinstance(v, str | int | float | bool) or (isinstance(v, float) and not math.isfinite(v)):
                raise SceneError(f"{key}.{_fmt(option)} = {_fmt(v)}: expected a string, a number or true/false")
            _number(f"{key}.{_fmt(option)}", v)
        return dict(value)
    raise SceneError(f"{key}: unsupported type")  # pragma: no cover


def from_dict(data: dict[str, Any], name: str = "scene") -> Scene:
    """Build and validate a Scene from nested dicts (as read from TOML); unknown keys are errors."""
    if not isinstance(data, dict):
        raise SceneError(f"scene must be a table, got {_fmt(data)}")
    sections = {}
    for section, values in data.items():
        if section == "name":
            name = values
            continue
        if section not in _SECTION_CLASSES:
            raise SceneError(f"unknown section {_fmt(section)} = {_fmt(values)} (known: {', '.join(_SECTION_CLASSES)})")
        if not isinstance(values, dict):
            raise SceneError(f"{section} = {_fmt(values)}: expected a table")
        cls = _SECTION_CLASSES[section]
        defaults = cls()
        known = {f.name for f in dataclasses.fields(cls)}
        kwargs = {}
        for key, value in values.items():
            if key not in known:
                raise SceneError(f"unknown key {f'{section}.{key}'!r} = {_fmt(value)} (known: {', '.join(sorted(known))})")
            kwargs[key] = _coerce(f"{section}.{key}", value, getattr(defaults, key))
        sections[section] = cls(**kwargs)
    check_name(name)
    scene = Scene(**sections, name=name)
    validate(scene)
    return scene


def check_name(name: Any) -> None:
    """The name becomes a folder (runs/NAME): a plain, non-empty file name."""
    if not isinstance(name, str):
        raise SceneError(f"name = {_fmt(name)}: expected a string")
    if name in ("", ".", "..") or "/" in name or "\\" in name or "\0" in name:
        raise SceneError(f"name = {_fmt(name)}: must be a plain file name (no '/', not empty, '.' or '..')")


def _relation(holds: Callable[[Scene], bool], message: Callable[[Scene], str]):
    return holds, message


def walls(scene: Scene) -> dict[str, float]:
    """The boundaries with a velocity (no-slip) and their angular velocities (rad/s), by boundary name: the
    bottom's disc and ring (a split bottom), the outer wall, and the inner cylinder (inner_radius > 0)."""
    d, g = scene.drive, scene.geometry
    found = {}
    if g.bottom == "split":
        found |= {"bottom_disc": d.disc_angular_velocity, "bottom_ring": d.ring_angular_velocity}
    found["wall"] = d.wall_angular_velocity
    if g.inner_radius > 0:
        found["inner_wall"] = d.inner_wall_angular_velocity
    return found


def error_estimate(scene: Scene) -> str:
    """The error bars' method (studies.error_bars) that solver.error_estimate names; "auto": "enriched" for the
    local law at degree 1 or 2 (benchmarks/error_estimates.md: its bars are within [1/3, 3] of the true error far
    more often than the two-level ones), else "two-level". studies.error_bars.solve_to_tolerance makes its own
    choice for "auto"."""
    chosen = scene.solver.error_estimate
    if chosen != "auto":
        return chosen
    return "enriched" if scene.solver.degree <= 2 and scene.material.rheology == "local" else "two-level"


def drive_scale(scene: Scene) -> float:
    """The largest |angular velocity| of the walls (rad/s): the scale of Omega, of the strain rate and of the
    regularisation (physics.regularisation_size is relative to it)."""
    return max(abs(v) for v in walls(scene).values())


RELATIONS = (  # checks that relate two keys, after every key's own checks
    _relation(lambda s: s.geometry.disc_radius < s.geometry.outer_radius,
              lambda s: f"geometry.disc_radius = {_fmt(s.geometry.disc_radius)}: must be smaller than "
                        f"geometry.outer_radius = {_fmt(s.geometry.outer_radius)}"),
    _relation(lambda s: s.geometry.inner_radius < s.geometry.disc_radius,
              lambda s: f"geometry.inner_radius = {_fmt(s.geometry.inner_radius)}: must be smaller than "
                        f"geometry.disc_radius = {_fmt(s.geometry.disc_radius)} (the split lies between the "
                        "cylinders)"),
    _relation(lambda s: s.geometry.inner_radius > 0 or s.drive.inner_wall_angular_velocity == 0,
              lambda s: f"drive.inner_wall_angular_velocity = {_fmt(s.drive.inner_wall_angular_velocity)}: there "
                        "is no inner cylinder (geometry.inner_radius = 0)"),
    _relation(lambda s: s.geometry.bottom == "split" or s.drive.disc_angular_velocity == 0,
              lambda s: f"drive.disc_angular_velocity = {_fmt(s.drive.disc_angular_velocity)}: a frictionless "
                        "bottom (geometry.bottom) turns nothing; set it to 0 and drive a cylinder"),
    _relation(lambda s: s.geometry.bottom == "split" or s.drive.ring_angular_velocity == 0,
              lambda s: f"drive.ring_angular_velocity = {_fmt(s.drive.ring_angular_velocity)}: a frictionless "
                        "bottom (geometry.bottom) turns nothing; set it to 0 and drive a cylinder"),
    _relation(lambda s: drive_scale(s) > 0,
              lambda s: f"drive.disc_angular_velocity = {_fmt(s.drive.disc_angular_velocity)} with every other "
                        "wall at rest: nothing drives the flow (and the velocity sets the scales)"),
    _relation(lambda s: s.material.mu_2 > s.material.mu_s,
              lambda s: f"material.mu_2 = {_fmt(s.material.mu_2)}: must be larger than material.mu_s = "
                        f"{_fmt(s.material.mu_s)}"),
    _relation(lambda s: s.drive.gravity != 0 or s.physics.surface_pressure != 0,
              lambda s: "drive.gravity = 0.0 with physics.surface_pressure = 0.0: the pressure would vanish "
                        "(a confining physics.surface_pressure keeps P > 0)"),
    _relation(lambda s: s.solver.regularisation_start >= s.physics.regularisation_size,
              lambda s: f"solver.regularisation_start = {_fmt(s.solver.regularisation_start)}: must be at least "
                        f"physics.regularisation_size = {_fmt(s.physics.regularisation_size)}"),
    _relation(lambda s: s.solver.newton != "primal-dual" or s.physics.regularisation == "sqrt",
              lambda s: f"solver.newton = 'primal-dual': needs physics.regularisation = 'sqrt', "
                        f"not {_fmt(s.physics.regularisation)}"),
    _relation(lambda s: s.solver.error_estimate != "enriched" or (s.solver.degree <= 2
                                                                  and s.material.rheology == "local"),
              lambda s: f"solver.error_estimate = 'enriched': needs solver.degree 1 or 2 and material.rheology = "
                        f"'local' (the non-local model's bars are two-level), not degree {s.solver.degree} and "
                        f"{_fmt(s.material.rheology)}"),
    _relation(lambda s: s.spinup.initial_step <= s.spinup.max_step,
              lambda s: f"spinup.initial_step = {_fmt(s.spinup.initial_step)}: must not exceed spinup.max_step = "
                        f"{_fmt(s.spinup.max_step)}"),
)


def validate(scene: Scene) -> None:
    """Raise SceneError naming the first key whose value fails a check of its own (the field's metadata, in
    the order of the sections and keys), then the first failed relation between keys."""
    for section, cls in _SECTION_CLASSES.items():
        values = getattr(scene, section)
        for f in dataclasses.fields(cls):
            value = getattr(values, f.name)
            for check in f.metadata.get("checks", ()):
                if not check.ok(value):
                    raise SceneError(f"{section}.{f.name} = {_fmt(value)}: {check.text}")
    for holds, message in RELATIONS:
        if not holds(scene):
            raise SceneError(message(scene))


def key_unit(dotted: str) -> str:
    """The unit of a scene key ("geometry.fill_height" -> "m"; "" for names and switches)."""
    section, name = dotted.split(".", 1)
    return next(f.metadata.get("unit", "") for f in dataclasses.fields(_SECTION_CLASSES[section]) if f.name == name)


def key_table() -> str:
    """The table of every scene key (markdown): default, unit, meaning and the allowed values, from the fields'
    metadata (the documentation's scene page is generated from it)."""
    lines = ["| key | default | unit | meaning | allowed |", "|---|---|---|---|---|"]
    for section, cls in _SECTION_CLASSES.items():
        defaults = cls()
        for f in dataclasses.fields(cls):
            checks = "; ".join(c.text.removeprefix("must be ") for c in f.metadata.get("checks", ()))
            doc = f.metadata.get("doc", "").replace("|", "/")
            lines.append(f"| `{section}.{f.name}` | `{_fmt(getattr(defaults, f.name))}` | {f.metadata.get('unit') or '-'} "
                         f"| {doc} | {checks or '-'} |")
    return "\n".join(lines)


def parse_assignment(text: str) -> tuple[str, Any]:
    """``"section.key=value"`` -> (key, value); the value is read as TOML (number, bool, list, "string"),
    or taken as a bare word (``--set physics.regularisation=sqrt``)."""
    if "=" not in text:
        raise SceneError(f"--set {_fmt(text)}: expected section.key=value")
    key, raw = (t.strip() for t in text.split("=", 1))
    if any(c in raw for c in "\n\r"):
        raise SceneError(f"--set {_fmt(text)}: the value must be on one line")
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except (tomllib.TOMLDecodeError, ValueError):  # ValueError: tomllib refuses ints of > 4300 digits
        if not re.fullmatch(r"[A-Za-z0-9_.+-]+", raw):
            raise SceneError(f"--set {_fmt(text)}: {_fmt(raw)} is neither a TOML value nor a bare word") from None
        value = raw
    return key, value


def set_value(data: dict[str, Any], key: str, value: Any) -> None:
    """Set a dotted key (``geometry.fill_height``) in nested scene dicts, creating the section."""
    parts = key.split(".")
    if len(parts) == 1 and parts[0] == "name":
        data["name"] = value
        return
    if len(parts) < 2:
        raise SceneError(f"--set {_fmt(key)}: expected section.key")
    node = data.setdefault(parts[0], {})
    for part in parts[1:-1]:
        if not isinstance(node, dict):
            raise SceneError(f"--set {_fmt(key)}: {part} is not a table")
        node = node.setdefault(part, {})
    if not isinstance(node, dict):
        raise SceneError(f"--set {_fmt(key)}: not a table")
    node[parts[-1]] = value


def read_toml(path: str | Path) -> dict[str, Any]:
    """A scene file as nested dicts; SceneError naming the file for a missing file or invalid TOML."""
    path = Path(path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise SceneError(f"scene file not found: {path}") from None
    except UnicodeDecodeError as err:
        raise SceneError(f"{path}: not valid UTF-8 (byte {err.start})") from None
    except OSError as err:
        raise SceneError(f"cannot read scene file {path}: {err.strerror}") from None
    try:
        return tomllib.loads(text)
    except (tomllib.TOMLDecodeError, ValueError) as err:  # ValueError: ints of > 4300 digits
        raise SceneError(f"{path}: not valid TOML ({str(err)[:200]})") from None


def load_scene(path: str | Path | None = None, overrides: dict[str, Any] | list[str] | None = None) -> Scene:
    """Read a scene file (or the defaults when ``path`` is None) and apply overrides.

    ``overrides``: {"geometry.fill_height": 0.12} or ["geometry.fill_height=0.12"] (the CLI's --set).
    """
    data = read_toml(path) if path is not None else {}
    name = data.pop("name", Path(path).stem if path is not None else "scene")
    if isinstance(overrides, list):
        overrides = dict(parse_assignment(t) for t in overrides)
    for key, value in (overrides or {}).items():
        set_value(data, key, value)
    if "name" in data:
        name = data.pop("name")
    mesh = data.get("mesh")
    if path is not None and isinstance(mesh, dict) and isinstance(mesh.get("file"), str) and mesh["file"]:
        mesh["file"] = str(Path(path).parent / Path(mesh["file"]).expanduser())  # relative to the scene file
    return from_dict(data, name=name)


def replace(scene: Scene, **changes: Any) -> Scene:
    """A copy of ``scene`` with dotted keys changed (``replace(s, **{"geometry.fill_height": 0.1})``)."""
    data = scene.to_dict()
    name = data.pop("name")
    for key, value in changes.items():
        set_value(data, key, value)
    return from_dict(data, name=data.pop("name", name))


MESH_SIZES = ("size", "disc_edge_size", "band_size", "surface_size")  # of a graded mesh, in grain diameters


def scale_mesh_sizes(scene: Scene, scale: float) -> Scene:
    """The scene with every size of its graded mesh times ``scale`` (< 1 refines, > 1 coarsens; the zones
    unchanged)."""
    return replace(scene, **{f"mesh.{k}": getattr(scene.mesh, k) * scale for k in MESH_SIZES})


def derived_numbers(scene: Scene) -> dict[str, float | None]:
    """Dimensionless numbers a granular physicist checks before a run (None where one is not defined,
    e.g. a pressure that underflows to 0)."""
    g, m, d = scene.geometry, scene.material, scene.drive
    omega0 = d.disc_angular_velocity
    mesh_size = g.outer_radius / scene.mesh.cells[0] / m.grain_diameter
    formulas = {
        "H/R_s": lambda: g.fill_height / g.disc_radius,
        "R_o/R_s": lambda: g.outer_radius / g.disc_radius,
        "R_s/d": lambda: g.disc_radius / m.grain_diameter,
        "H/d": lambda: g.fill_height / m.grain_diameter,
        "typical_strain_rate": lambda: abs(omega0),
        # I at mid-depth for |gamma_dot| = Omega_0
        "typical_inertial_number": lambda: abs(omega0) * m.grain_diameter / math.sqrt(
            (m.volume_fraction * m.grain_density * d.gravity * g.fill_height / 2 + scene.physics.surface_pressure)
            / m.grain_density),
        "regularisation_rate": lambda: scene.physics.regularisation_size * abs(omega0),
        "mesh_size/d": lambda: scene.mesh.size if scene.mesh.kind == "graded" else mesh_size,
        "disc_edge_size/d": lambda: scene.mesh.disc_edge_size if scene.mesh.kind == "graded" else mesh_size,
        "Omega_0/sqrt(g/d)": lambda: omega0 / math.sqrt(d.gravity / m.grain_diameter),
        "Froude Omega_0^2 R_s/g": lambda: omega0**2 * g.disc_radius / d.gravity,
    }
    out = {}
    for name, formula in formulas.items():
        try:
            value = formula()
        except (ArithmeticError, ValueError):  # overflow, or a division by a quantity that underflowed
            value = None
        out[name] = value if value is None or math.isfinite(value) else None
    return out
