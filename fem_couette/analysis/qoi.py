"""Quantities of interest of a split-bottom flow, as in Jop (2008) and Fenistein & van Hecke (2003).

All quantities are computed from point samples taken identically on every rank, so that a parallel run
reports the same numbers as a serial one.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.optimize import least_squares, leastsq
from scipy.special import erf

from fem_couette.discretisation.sampling import PointSampler, grid, lagrange_triangulation

OPEN_BELOW = 0.03  # omega_p below: the band reaches the free surface (Jop 2008)
CLOSED_ABOVE = 0.97  # omega_p above: the band closes into a dome under a resting surface


def precession(omega_top: float, omega_disc: float, omega_ring: float = 0.0) -> float:
    """omega_p = (Omega_disc - Omega(r=0, z=H)) / (Omega_disc - Omega_ring): 1 - Omega(0, H) / Omega_0 in Jop's
    cell (the ring at rest)."""
    if omega_ring == 0:
        return 1.0 - omega_top / omega_disc
    return (omega_disc - omega_top) / (omega_disc - omega_ring)


def regime(omega_p: float) -> str:
    """Open below OPEN_BELOW, closed above CLOSED_ABOVE, intermediate between (Jop 2008)."""
    if omega_p < OPEN_BELOW:
        return "open"
    if omega_p > CLOSED_ABOVE:
        return "closed"
    return "intermediate"


def erf_profile(x, centre, width):
    """Omega / Omega_0 = 1/2 + 1/2 erf((x_c - x) / W)."""
    return 0.5 + 0.5 * erf((centre - x) / width)


LM_EVALUATIONS = 200  # fit_band's Levenberg-Marquardt budget (its comment gives the measurement)


def fit_band(x: np.ndarray, profile: np.ndarray, scale: float) -> tuple[float, float]:
    """Least-squares fit of ``erf_profile`` to a normalised profile; returns (centre, width).

    Start: the first crossing of 1/2, width scale/10. Tolerances are at round-off so that the fit, not the
    optimiser, decides the digits (serial and parallel agree to 1e-10). Levenberg-Marquardt on (centre,
    log width) with the analytic Jacobian; a result outside the bounds below (a profile with no band in it, or
    a step narrower than the samples) is redone with the bounded trust-region fit.
    """
    ok = np.isfinite(profile)
    x, profile = x[ok], profile[ok]
    below = np.flatnonzero(profile < 0.5)
    centre0 = x[below[0]] if len(below) else x[-1]
    width0 = 0.1 * scale
    lower, upper = [x.min() - scale, 1e-6 * scale], [x.max() + scale, 10 * scale]
    tolerances = {"xtol": 1e-15, "ftol": 1e-15, "gtol": 1e-15}

    def residual(p):
        return erf_profile(x, p[0], p[1]) - profile

    def log_residual(q):
        return residual((q[0], math.exp(q[1])))

    def log_jacobian(q):
        width = math.exp(q[1])
        u = (q[0] - x) / width
        slope = np.exp(-u * u) / (math.sqrt(math.pi) * width)  # d profile / d centre
        return np.column_stack([slope, -slope * u * width])  # d / d log(width) = width d / d width

    # MINPACK's lmder through leastsq: the same iterations as least_squares(method="lm"), half its overhead.
    # maxfev: the fits that converged took at most 69 evaluations (595 fits, the 80 meshes of
    # benchmarks/error_estimates; 35 on the annulus, the cells' demo scenes, both rheologies), and one that runs
    # out is redone below from the same start, whatever it reached. At 2000 the annulus' sub-grain local band ran
    # it out four times per solve's quantities, 0.2 s of its 0.25 s
    q, _, _, _, status = leastsq(log_residual, [centre0, math.log(width0)], Dfun=log_jacobian, full_output=True,
                                 diag=[1.0 / scale, 1.0], maxfev=LM_EVALUATIONS, **tolerances)
    centre, width = float(q[0]), math.exp(q[1])
    if status in (1, 2, 3, 4) and lower[0] <= centre <= upper[0] and lower[1] <= width <= upper[1]:
        return centre, width
    def jacobian(p):
        u = (p[0] - x) / p[1]
        slope = np.exp(-u * u) / (math.sqrt(math.pi) * p[1])
        return np.column_stack([slope, -slope * u])

    # analytic Jacobian and a bounded budget: a step narrower than the samples (the local law's sub-grain band
    # in annular shear) drives the width to its bound, which took 2000 finite-difference evaluations (6 s)
    fit = least_squares(residual, [centre0, width0], jac=jacobian, x_scale=[scale, 0.1 * scale],
                        bounds=(lower, upper), max_nfev=200, **tolerances)
    return float(fit.x[0]), float(fit.x[1])


ZOOMS = 4  # at most; each samples 4x finer, so a band down to 1/256 of the first spacing is resolved


def resolved_band(x: np.ndarray, profile: np.ndarray, sample, scale: float) -> tuple[float, float]:
    """``fit_band``, sampling again where the samples do not resolve the band.

    A fitted width under two sample spacings (the local law's sub-grain band in annular shear) is not a
    measurement: the fit then slides between samples and its digits depend on round-off (serial and parallel
    differed by 1e-5). So while that holds (at most ZOOMS times), ``sample(xs)`` (the normalised profile at xs,
    collective) is read at 65 points over +-8 spacings around the last grid's first sample below 1/2, 4x finer,
    and the fit is redone on all samples. The window comes from the samples, not from the unresolved fit, so
    every rank, serial or parallel, reads the same points.
    """
    all_x, all_profile = x, profile
    centre, width = fit_band(x, profile, scale)
    for _ in range(ZOOMS):
        spacing = float(x[1] - x[0])
        if width >= 2 * spacing:
            break
        below = np.flatnonzero(profile < 0.5)
        middle = x[below[0]] if len(below) else x[-1]
        x = np.linspace(max(all_x[0], middle - 8 * spacing), min(all_x[-1], middle + 8 * spacing), 65)
        profile = sample(x)
        all_x, order = np.unique(np.concatenate([all_x, x]), return_index=True)
        all_profile = np.concatenate([all_profile, profile])[order]
        centre, width = fit_band(all_x, all_profile, scale)
    return centre, width


def band_contours(points: np.ndarray, triangles: np.ndarray, values: np.ndarray, level: float) -> list[np.ndarray]:
    """Lines (N x 2 arrays of r, z) where the piecewise-linear field (sampling.lagrange_triangulation) equals
    ``level``, longest first.

    Marching triangles: a node is above when its value >= level; on each edge between an above and a below
    node the crossing is interpolated linearly (from the edge's lower-numbered node, so that both triangles
    of an edge find the same point). A crossing exactly at a node (the split point carries Omega_0 / 2) is
    that node. The segments are then chained through the crossings they share.
    """
    above = values[triangles] >= level
    crossed = triangles[(above.sum(axis=1) % 3) > 0]
    if not len(crossed):
        return []
    a, b = crossed, np.roll(crossed, -1, axis=1)  # the three edges (a_k, b_k) of each triangle
    differs = (values[a] >= level) != (values[b] >= level)
    lo, hi = np.minimum(a[differs], b[differs]), np.maximum(a[differs], b[differs])  # two per triangle
    t = (level - values[lo]) / (values[hi] - values[lo])
    at_node = (t == 0.0) | (t == 1.0)
    node = np.where(t == 0.0, lo, hi)
    key = np.where(at_node, node * (len(values) + 1), lo * (len(values) + 1) + hi)
    xy = np.where(at_node[:, None], points[node], points[lo] + t[:, None] * (points[hi] - points[lo]))
    _, first, ends = np.unique(key, return_index=True, return_inverse=True)
    ends = ends.reshape(-1, 2)
    ends = ends[ends[:, 0] != ends[:, 1]]  # a triangle touching the level only at a node
    lines = [_canonical(line) for line in _chain(ends, xy[first])]
    return sorted(lines, key=lambda line: (-np.sum(np.hypot(*np.diff(line, axis=0).T)), *line[0][::-1]))


def _canonical(line: np.ndarray) -> np.ndarray:
    """The same line whatever the numbering of the nodes (serial or parallel): an open line runs from its
    lower end (smaller z, then r); a closed one starts at its lowest point and runs counter-clockwise."""
    def lower(p, q):
        return (p[1], p[0]) < (q[1], q[0])

    if len(line) > 2 and np.array_equal(line[0], line[-1]):
        ring = line[:-1]
        start = min(range(len(ring)), key=lambda k: (ring[k][1], ring[k][0]))
        ring = np.roll(ring, -start, axis=0)
        area = np.sum(ring[:, 0] * np.roll(ring[:, 1], -1) - np.roll(ring[:, 0], -1) * ring[:, 1])
        if area < 0:
            ring = np.vstack([ring[:1], ring[1:][::-1]])
        return np.vstack([ring, ring[:1]])
    return line[::-1] if lower(line[-1], line[0]) else line


def _chain(segments: np.ndarray, xy: np.ndarray) -> list[np.ndarray]:
    """Polylines through ``segments`` (pairs of crossing ids; a crossing is shared by at most two segments
    except at a node on the level), open lines from their ends first, then closed loops."""
    touching: dict[int, list[int]] = {}
    for k, (i, j) in enumerate(segments.tolist()):
        touching.setdefault(i, []).append(k)
        touching.setdefault(j, []).append(k)
    used = np.zeros(len(segments), dtype=bool)
    lines = []
    starts = [i for i, ks in touching.items() if len(ks) == 1] + list(touching)
    for start in starts:
        path, current = [start], start
        while True:
            nxt = next((k for k in touching[current] if not used[k]), None)
            if nxt is None:
                break
            used[nxt] = True
            i, j = segments[nxt]
            current = j if i == current else i
            path.append(current)
        if len(path) > 1:
            lines.append(xy[path])
    return lines


def band_levels(omega_disc: float, omega_top: float, kind: str, omega_ring: float = 0.0) -> dict[str, float]:
    """Band = where Omega is the mean of the two neighbouring rigid zones.

    open: the disc zone and the outside at the ring's rate -> (Omega_disc + Omega_ring) / 2; closed: the disc
    zone and the dome top -> the same; intermediate: the lower band between the disc zone and the precessing top
    (Omega_disc + Omega_top) / 2, the upper band between the top and the outside (Omega_top + Omega_ring) / 2.
    ``omega_disc``, ``omega_ring``: the two sides of the band (analysis.qoi.sides) in any cell.
    """
    if kind == "intermediate":
        return {"lower": 0.5 * (omega_disc + omega_top), "upper": 0.5 * (omega_top + omega_ring)}
    return {"main": 0.5 * (omega_disc + omega_ring)}


def sides(scene) -> tuple[float, float]:
    """The angular velocities of the two rigid zones a band separates, inside and outside: the disc and the
    ring of a split bottom; over a frictionless bottom the inner cylinder (or, with the axis, the outer wall:
    nothing drives a band then) and the outer wall."""
    d, g = scene.drive, scene.geometry
    if g.bottom == "split":
        return d.disc_angular_velocity, d.ring_angular_velocity
    inner = d.inner_wall_angular_velocity if g.inner_radius > 0 else d.wall_angular_velocity
    return inner, d.wall_angular_velocity


DEPTHS = (0.9, 0.75, 0.5)  # z / H of the lines below the free surface where open bands are also fitted


class Probes:
    """The points the quantities of interest are read at (the top of the axis where there is one, the free
    surface, the axis, and the horizontal lines z = f H, f in DEPTHS), with their cells found once: a spin-up
    reads them after every step."""

    def __init__(self, mesh, scene, samples_per_grain: float = 1.0):
        H = scene.geometry.fill_height
        self.r, self.z = sample_axes(scene, samples_per_grain)
        self.axis = scene.geometry.inner_radius == 0
        lines = [np.column_stack([self.r, np.full_like(self.r, f * H)]) for f in (1.0, *DEPTHS)]
        top, along = ([[[0.0, H]]], [np.column_stack([np.zeros_like(self.z), self.z])]) if self.axis else ([], [])
        self.sampler = PointSampler(mesh, np.vstack([*top, *lines, *along]))

    def __call__(self, omega) -> tuple[float | None, np.ndarray, np.ndarray | None, dict[float, np.ndarray]]:
        """Omega at the top of the axis, along the free surface, along the axis (None without an axis), and
        along z = f H."""
        values = self.sampler(omega)
        n, first = len(self.r), int(self.axis)
        rows = values[first:first + n * (1 + len(DEPTHS))].reshape(1 + len(DEPTHS), n)
        top = float(values[0]) if self.axis else None
        axis = values[first + n * (1 + len(DEPTHS)):] if self.axis else None
        return top, rows[0], axis, dict(zip(DEPTHS, rows[1:]))


def _regime_at_the_inner_cylinder(profile: np.ndarray) -> str:
    """With an inner cylinder there is no axis to precess: open while the surface at the inner cylinder turns
    with the inner zone (the normalised profile above CLOSED_ABOVE there), closed when the band has reached the
    cylinder (below OPEN_BELOW there), intermediate between."""
    inner = float(profile[0])
    return "open" if inner > CLOSED_ABOVE else "closed" if inner < OPEN_BELOW else "intermediate"


def quantities(omega, scene, contours: bool = True, probes: Probes | None = None) -> dict:
    """Precession (with an axis), regime, surface and axis erf bands and (``contours``) the band contours and,
    unless closed, the erf bands on the lines z = f H (f in DEPTHS); torques come from the forms
    (steady.torques). The profiles are normalised between the band's two sides (``sides``): (Omega -
    Omega_out) / (Omega_in - Omega_out), i.e. Omega / Omega_0 in Jop's cell. A flow without two sides (a rigid
    rotation) has no band."""
    Rs = scene.geometry.disc_radius
    inside, outside = sides(scene)
    probes = probes or Probes(omega.function_space.mesh, scene)
    r, z = probes.r, probes.z
    omega_top, surface, axis, below = probes(omega)
    banded = inside != outside

    def normalised(values):
        return (values - outside) / (inside - outside)

    if omega_top is not None and scene.geometry.bottom == "split" and (banded or inside != 0):
        # without a band (disc and ring alike: a rigid rotation) the top's lag behind the disc, 1 - Omega_top/Omega_disc
        omega_p = precession(omega_top, inside, outside) if banded else 1.0 - omega_top / inside
        kind = regime(omega_p)
    else:
        omega_p = None
        kind = _regime_at_the_inner_cylinder(normalised(surface)) if banded else None
    out = {"omega_top": omega_top, "precession": omega_p, "regime": kind}
    out["surface_band"] = None
    out["axis_band"] = None
    mesh, H = omega.function_space.mesh, scene.geometry.fill_height

    def along(line):  # the normalised profile at the points line(xs), for resolved_band's zoom
        return lambda xs: normalised(PointSampler(mesh, line(xs))(omega))

    def along_r(height):
        return along(lambda xs: np.column_stack([xs, np.full_like(xs, height)]))

    if banded and kind != "closed":
        centre, width = resolved_band(r, normalised(surface), along_r(H), Rs)
        out["surface_band"] = {"centre/R_s": centre / Rs, "width/R_s": width / Rs}
    if banded and axis is not None and kind != "open":
        along_axis = along(lambda xs: np.column_stack([np.zeros_like(xs), xs]))
        centre, width = resolved_band(z, normalised(axis), along_axis, Rs)
        out["axis_band"] = {"centre/R_s": centre / Rs, "width/R_s": width / Rs}

    if not contours:
        return out
    out["depth_bands"] = None
    if banded and kind != "closed":  # where the width is measured: the same erf fit on lines below the surface
        out["depth_bands"] = {}
        for f, profile in below.items():
            centre, width = resolved_band(r, normalised(profile), along_r(f * H), Rs)
            out["depth_bands"][f"{f:g}"] = {"z/H": f, "centre/R_s": centre / Rs, "width/R_s": width / Rs}
    triangulation = lagrange_triangulation(omega)
    contours = {}
    levels = band_levels(inside, omega_top if omega_top is not None else inside, kind or "open", outside)
    for name, level in (levels.items() if banded else ()):
        lines = band_contours(*triangulation, level)
        contours[name] = {"level/Omega_0": level / (inside - outside),  # 0 outside, 1 inside
                          "r/R_s": (lines[0][:, 0] / Rs).tolist() if lines else [],
                          "z/R_s": (lines[0][:, 1] / Rs).tolist() if lines else []}
    out["band_contours"] = contours
    return out


def sample_axes(scene, samples_per_grain: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """r in [R_i, R_o] and z in [0, H] at ``samples_per_grain`` points per grain diameter (at least 64, 32)."""
    g, d = scene.geometry, scene.material.grain_diameter
    width = g.outer_radius - g.inner_radius
    r = np.linspace(g.inner_radius, g.outer_radius, max(64, math.ceil(samples_per_grain * width / d)) + 1)
    z = np.linspace(0.0, g.fill_height, max(32, math.ceil(samples_per_grain * g.fill_height / d)) + 1)
    return r, z


PICTURE_SAMPLES = 1200  # at most, along either side of the section: a picture's pixels, not the mesh's


def picture_grid(omega, scene) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(r, z, Omega on r x z), one sample per grain diameter, at most PICTURE_SAMPLES along a side: the
    picture of a solution."""
    g, d = scene.geometry, scene.material.grain_diameter
    per_grain = min(1.0, PICTURE_SAMPLES * d / max(g.outer_radius - g.inner_radius, g.fill_height))
    r, z = sample_axes(scene, per_grain)
    return r, z, grid(omega, r, z)
