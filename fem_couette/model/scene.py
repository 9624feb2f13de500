"""Scene: the whole description of one split-bottom Couette computation, read from TOML.

A scene is a tree of dataclasses. Every key has a default, every value is range-checked, and an unknown key
is an error, so a typo never silently falls back to a default. Units are SI; mesh sizes are in grain
diameters, regularisation sizes relative to the typical strain rate ``Omega_0``.
"""

from __future__ import annotations

import dataclasses
import math
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any


class SceneError(ValueError):
    """A scene value, key or file that cannot be used; the message names it."""


@dataclass
class Geometry:
    """Radial section [0, outer_radius] x [0, fill_height]; the bottom is split at disc_radius (m)."""

    disc_radius: float = 0.09  # R_s = 180 d
    outer_radius: float = 0.135  # R_o = 1.5 R_s: far enough that the wall barely touches the band
    fill_height: float = 0.06325  # H = 126.5 d, the paper's transition height


@dataclass
class Material:
    """Grains and their local mu(I) law, mu(I) = mu_s + (mu_2 - mu_s) / (I_0 / I + 1).

    Defaults: the glass beads of Jop, Forterre & Pouliquen, Nature 441, 727 (2006).
    """

    grain_diameter: float = 0.5e-3
    grain_density: float = 2450.0
    volume_fraction: float = 0.6
    mu_s: float = math.tan(math.radians(20.9))
    mu_2: float = math.tan(math.radians(32.76))
    I_0: float = 0.279


@dataclass
class Drive:
    """Angular velocities of the bottom disc, the bottom ring and the wall (rad/s), and gravity (m/s^2)."""

    disc_angular_velocity: float = 0.16
    ring_angular_velocity: float = 0.0
    wall_angular_velocity: float = 0.0
    gravity: float = 9.81


REGULARISATIONS = ("sqrt", "papanastasiou")


@dataclass
class Physics:
    """Which terms the model carries.

    centripetal_pressure: add phi rho_s int_0^r Omega^2 r' dr' to the hydrostatic pressure (flat surface).
    regularisation: how |gamma_dot| -> 0 is made finite, with size eps = regularisation_size * Omega_0:
      "sqrt":          eta = mu(I) P / sqrt(|gamma_dot|^2 + eps^2); the stress is mu(I) P (1 - eps^2/2|gamma_dot|^2)
                       where |gamma_dot| >> eps, and the rigid zones creep at |gamma_dot| ~ eps.
      "papanastasiou": eta = mu_s P (1 - exp(-|gamma_dot|/eps)) / |gamma_dot| + (mu(I) - mu_s) P / |gamma_dot|;
                       only the yield part is regularised, with an exponentially small error where
                       |gamma_dot| >> eps.
    surface_pressure: a surcharge (Pa) added to P; 0 is the paper's stress-free surface.
    """

    centripetal_pressure: bool = False
    regularisation: str = "sqrt"
    regularisation_size: float = 1e-4
    surface_pressure: float = 0.0


MESH_KINDS = ("graded", "uniform")
BAND_GUIDES = ("expected", "computed")
NEWTON_KINDS = ("auto", "primal", "primal-dual")


@dataclass
class Mesh:
    """Mesh of the radial section.

    kind "graded": Gmsh (meshes/split_bottom.geo), sizes in grain diameters: ``size`` far away, ``disc_edge_size``
    within ``disc_edge_zone`` of the disc edge (r = R_s, z = 0) where the bottom velocity jumps, ``band_size``
    within ``band_zone`` of the band, ``surface_size`` within ``surface_zone`` of the free surface.
    ``band_guide`` says where the band is: "expected", a guess from H / R_s (mesh.expected_band: Fenistein's
    open path or a dome); "computed", the band contours (both bands in the two-band regime) of a first solve
    on meshes ``guide_coarsening`` times coarser in every size, which is then also Newton's start.
    kind "uniform": a structured grid of ``cells`` = [n_r, n_z] rectangles, each cut into two triangles (the
    paper's 72 x 72 finite-difference grid is cells = [72, 72]).
    """

    kind: str = "graded"
    size: float = 8.0
    disc_edge_size: float = 0.5
    disc_edge_zone: float = 15.0
    band_size: float = 3.0
    band_zone: float = 15.0
    surface_size: float = 4.0
    surface_zone: float = 5.0
    band_guide: str = "expected"
    guide_coarsening: float = 4.0
    cells: list[int] = field(default_factory=lambda: [72, 72])


@dataclass
class Solver:
    """Discretisation and Newton continuation.

    Newton (PETSc SNES, MUMPS LU) is run for a sequence of regularisation sizes from ``regularisation_start``
    down to physics.regularisation_size; each stage divides the size by a factor that starts at
    ``continuation_factor``, grows when Newton needs at most ``easy_iterations`` and is cut (the stage retried
    from the last converged field) when Newton fails, at most ``max_cuts`` times in a row.
    ``newton``: "primal" is Newton with the exact Jacobian and a backtracking line search; "primal-dual"
    (fem_couette.primal_dual) carries the yield direction as a bounded dual variable and takes full steps;
    "auto" picks primal-dual for the sqrt regularisation. Measured on the paper scenes (benchmarks/newton.md):
    primal-dual with one continuation stage (factor 1e-4) needs 36-42 iterations from rest where primal with
    factor 0.1 needed 83-110; one warm-started solve from a neighbouring solution needs 18-21.
    ``start_at_target``: primal-dual Newton first solves at the target regularisation straight from rest
    (its first step is the lagged-viscosity one; its budget is 2 x ``max_iterations``, that of the two stages it
    replaces), and runs the continuation only if that fails: 21-26 Newton iterations where the continuation
    took 28-36 (paper scenes, graded P2 at h x 4 and h / 2).
    Convergence: residual norm (an out-of-balance torque) below ``torque_tolerance`` times the torque scale
    mu_s phi rho_s g H R_s^3.
    ``petsc_options`` are passed to PETSc as they are (e.g. {snes_monitor = ""}).
    """

    degree: int = 2
    quadrature_degree: int = 0  # 0: 3 * degree. benchmarks/quadrature.md (paper_open): P2 at 4 points needed
    #   126 Newton iterations, at 6 only 88 (10: 84); QoIs move by < 2 % of their own discretisation error
    regularisation_start: float = 1.0
    start_at_target: bool = True
    continuation_factor: float = 1e-4
    easy_iterations: int = 4
    max_cuts: int = 6
    torque_tolerance: float = 1e-10
    newton: str = "auto"  # "primal", "primal-dual" (sqrt regularisation only), "auto": primal-dual where it applies
    max_iterations: int = 30
    petsc_options: dict[str, Any] = field(default_factory=dict)


@dataclass
class Spinup:
    """Time-dependent solve from rest (``fem-couette spinup``): phi rho_s r^2 dOmega/dt + momentum = 0.

    Variable-step BDF2 (backward Euler for the first step), step size from a local error estimate
    (predictor-corrector difference, root mean square over the free dofs) kept below ``time_tolerance`` x Omega_0
    per step, at most ``max_step``.
    The disc starts impulsively (ramp_time = 0) or ramps linearly over ``ramp_time``. Steady when the relative
    change of Omega (max |dOmega| / Omega_0) and of the disc torque per unit time both fall below
    ``steady_tolerance`` (1/s) on two successive steps. XDMF frames every ``output_every`` steps.
    """

    ramp_time: float = 0.0
    initial_step: float = 1e-4
    max_step: float = 1.0
    time_tolerance: float = 1e-3
    steady_tolerance: float = 1e-4
    end_time: float = 1000.0
    max_steps: int = 5000
    output_every: int = 5


@dataclass
class Scene:
    geometry: Geometry = field(default_factory=Geometry)
    material: Material = field(default_factory=Material)
    drive: Drive = field(default_factory=Drive)
    physics: Physics = field(default_factory=Physics)
    mesh: Mesh = field(default_factory=Mesh)
    solver: Solver = field(default_factory=Solver)
    spinup: Spinup = field(default_factory=Spinup)
    name: str = "scene"

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @property
    def quadrature_degree(self) -> int:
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


def _positive(key: str, value: float) -> None:
    if not (value > 0 and math.isfinite(value)):
        raise SceneError(f"{key} = {_fmt(value)}: must be positive and finite")


def validate(scene: Scene) -> None:
    """Raise SceneError naming the first key whose value is out of range."""
    g, m, d, p, me, s = scene.geometry, scene.material, scene.drive, scene.physics, scene.mesh, scene.solver
    for section, obj in (("geometry", g), ("material", m)):
        for f in dataclasses.fields(obj):
            _positive(f"{section}.{f.name}", getattr(obj, f.name))
    if g.disc_radius >= g.outer_radius:
        raise SceneError(
            f"geometry.disc_radius = {_fmt(g.disc_radius)}: must be smaller than geometry.outer_radius = {_fmt(g.outer_radius)}")
    if m.volume_fraction > 1:
        raise SceneError(f"material.volume_fraction = {_fmt(m.volume_fraction)}: must be at most 1")
    if m.mu_2 <= m.mu_s:
        raise SceneError(f"material.mu_2 = {_fmt(m.mu_2)}: must be larger than material.mu_s = {_fmt(m.mu_s)}")
    for f in dataclasses.fields(d):
        v = getattr(d, f.name)
        if not math.isfinite(v):
            raise SceneError(f"drive.{f.name} = {_fmt(v)}: must be finite")
    if d.disc_angular_velocity == 0:
        raise SceneError("drive.disc_angular_velocity = 0.0: must be non-zero (it sets the scales)")
    if d.gravity < 0:
        raise SceneError(f"drive.gravity = {_fmt(d.gravity)}: must not be negative")
    if p.regularisation not in REGULARISATIONS:
        raise SceneError(f"physics.regularisation = {_fmt(p.regularisation)}: must be one of {', '.join(REGULARISATIONS)}")
    _positive("physics.regularisation_size", p.regularisation_size)
    if not (p.surface_pressure >= 0 and math.isfinite(p.surface_pressure)):
        raise SceneError(f"physics.surface_pressure = {_fmt(p.surface_pressure)}: must be non-negative and finite")
    if d.gravity == 0 and p.surface_pressure == 0:
        raise SceneError("drive.gravity = 0.0 with physics.surface_pressure = 0.0: the pressure would vanish")
    if me.kind not in MESH_KINDS:
        raise SceneError(f"mesh.kind = {_fmt(me.kind)}: must be one of {', '.join(MESH_KINDS)}")
    for key in ("size", "disc_edge_size", "disc_edge_zone", "band_size", "band_zone", "surface_size", "surface_zone"):
        _positive(f"mesh.{key}", getattr(me, key))
    if me.band_guide not in BAND_GUIDES:
        raise SceneError(f"mesh.band_guide = {_fmt(me.band_guide)}: must be one of {', '.join(BAND_GUIDES)}")
    if not (me.guide_coarsening >= 1 and math.isfinite(me.guide_coarsening)):
        raise SceneError(f"mesh.guide_coarsening = {_fmt(me.guide_coarsening)}: must be finite and at least 1")
    if len(me.cells) != 2 or min(me.cells) < 1:
        raise SceneError(f"mesh.cells = {_fmt(me.cells)}: must be two positive integers [n_r, n_z]")
    if s.degree not in (1, 2, 3):
        raise SceneError(f"solver.degree = {_fmt(s.degree)}: must be 1, 2 or 3")
    if s.quadrature_degree < 0:
        raise SceneError(f"solver.quadrature_degree = {_fmt(s.quadrature_degree)}: must be >= 0 (0 = automatic)")
    _positive("solver.regularisation_start", s.regularisation_start)
    if s.regularisation_start < p.regularisation_size:
        raise SceneError(
            f"solver.regularisation_start = {_fmt(s.regularisation_start)}: must be at least "
            f"physics.regularisation_size = {_fmt(p.regularisation_size)}")
    if not 0 < s.continuation_factor < 1:
        raise SceneError(f"solver.continuation_factor = {_fmt(s.continuation_factor)}: must lie in (0, 1)")
    for key in ("easy_iterations", "max_iterations"):
        if getattr(s, key) < 1:
            raise SceneError(f"solver.{key} = {_fmt(getattr(s, key))}: must be at least 1")
    if s.max_cuts < 0:
        raise SceneError(f"solver.max_cuts = {_fmt(s.max_cuts)}: must be >= 0")
    _positive("solver.torque_tolerance", s.torque_tolerance)
    if s.newton not in NEWTON_KINDS:
        raise SceneError(f"solver.newton = {_fmt(s.newton)}: must be one of {', '.join(NEWTON_KINDS)}")
    if s.newton == "primal-dual" and p.regularisation != "sqrt":
        raise SceneError(f"solver.newton = 'primal-dual': needs physics.regularisation = 'sqrt', "
                         f"not {_fmt(p.regularisation)}")
    sp = scene.spinup
    if not (sp.ramp_time >= 0 and math.isfinite(sp.ramp_time)):
        raise SceneError(f"spinup.ramp_time = {_fmt(sp.ramp_time)}: must be non-negative and finite")
    for key in ("initial_step", "max_step", "time_tolerance", "steady_tolerance", "end_time"):
        _positive(f"spinup.{key}", getattr(sp, key))
    if sp.initial_step > sp.max_step:
        raise SceneError(f"spinup.initial_step = {_fmt(sp.initial_step)}: must not exceed spinup.max_step = {_fmt(sp.max_step)}")
    for key in ("max_steps", "output_every"):
        if getattr(sp, key) < 1:
            raise SceneError(f"spinup.{key} = {_fmt(getattr(sp, key))}: must be at least 1")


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
