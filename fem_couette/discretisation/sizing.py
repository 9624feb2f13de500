"""The size of a run, estimated from its scene before anything is meshed, and the limits beyond which a run is
refused unless forced (it is far outside the cell's physics, or it would not fit the machine).

Cells of a graded mesh: Gmsh's size field (meshes/split_bottom.geo) is h_far everywhere except in three
zones, and a triangle of side h covers sqrt(3)/4 h^2. So

    cells ~ A / (a h_far^2) + sum over zones of (cells at the zone's size - cells at h_far),  a = sqrt(3)/4,

with the band zone (a strip of half width band_zone at band_size, widening linearly to h_far over another
band_zone, along the expected band path from the disc edge), the surface zone (the
same under the free surface) and the disc-edge zone (a half disc in which h grows linearly from
disc_edge_size at the edge to h_far at disc_edge_zone). Overlaps are counted twice; Gmsh's triangles come
out somewhat smaller than h near boundaries: on the paper scenes (sizes / 2 to x 4, H/R_s 0.22 to 3.3) the
estimate was 0.78-1.09 of Gmsh's count (tests/test_reliability.py checks 0.75-1.25).
Dofs of P_k Lagrange on triangles: ~ k^2 / 2 per cell (vertices ~ cells / 2, edges ~ 3 cells / 2).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass

from fem_couette.model.laws import fenistein_centre

# Beyond these a run is refused unless forced (--force).
MAX_HEIGHT_RATIO = 5.0  # H/R_s: the closed dome reaches ~0.7 R_s; grains above 5 R_s only add resting weight
MAX_DOFS = 2_000_000
BYTES_PER_DOF = 6000  # measured: 2.1 GB for 367k dofs (graded P2, LU by MUMPS), with a margin
MEMORY_FRACTION = 0.5  # of the machine's memory
TRIANGLE = math.sqrt(3) / 4


@dataclass(frozen=True)
class Estimate:
    """The size of a run: cells, dofs and the memory its LU needs."""
    cells: int
    dofs: int
    memory_bytes: int

    def __str__(self) -> str:
        return f"~{self.cells:,} cells, ~{self.dofs:,} dofs, ~{self.memory_bytes / 1e9:.1f} GB"


def _zone_cells(length: float, half_width: float, h_zone: float, h_far: float, sides: int) -> float:
    """Extra cells of a strip along a line: ``half_width`` at ``h_zone`` then a linear ramp to ``h_far`` over
    another ``half_width``, on ``sides`` sides of the line, less the far-field cells of the same area."""
    if h_zone >= h_far:
        return 0.0
    inner = half_width / h_zone**2
    ramp = half_width / (h_zone * h_far)  # integral of 1/h(s)^2 for h linear from h_zone to h_far over half_width
    return sides * length * (inner + ramp - 2 * half_width / h_far**2) / TRIANGLE


def _edge_cells(radius: float, h_edge: float, h_far: float) -> float:
    """Extra cells of the half disc around the disc edge where h = h_edge + (h_far - h_edge) rho / radius."""
    if h_edge >= h_far or radius <= 0:
        return 0.0
    b = (h_far - h_edge) / radius
    integral = math.pi / b**2 * (math.log(h_far / h_edge) + h_edge / h_far - 1)  # of pi rho / h^2 d rho
    return (integral - math.pi * radius**2 / 2 / h_far**2) / TRIANGLE


def _band_length(disc_radius: float, fill_height: float) -> float:
    """Length of the expected band path (mesh.expected_band): open, nearly straight from (R_s, 0) to
    (R_c, H) with R_s - R_c = R_s (H/R_s)^(5/2); closed, a quarter ellipse of semi-axes R_s and 0.7 R_s
    (Ramanujan's perimeter)."""
    ratio = fill_height / disc_radius
    if ratio < 0.7:
        return math.hypot(fill_height, disc_radius * (1 - fenistein_centre(ratio)))
    a, b = disc_radius, 0.7 * disc_radius
    return math.pi / 4 * (3 * (a + b) - math.sqrt((3 * a + b) * (a + 3 * b)))


def estimate(scene) -> Estimate:
    """Cells, dofs and memory of a steady solve of ``scene`` (module docstring)."""
    g, d, m = scene.geometry, scene.material.grain_diameter, scene.mesh
    k = scene.solver.degree
    if m.kind == "uniform":
        n_r, n_z = m.cells
        cells = 2 * n_r * n_z
        dofs = (k * n_r + 1) * (k * n_z + 1)
    else:
        h = m.size * d
        area = g.outer_radius * g.fill_height
        band = _band_length(g.disc_radius, g.fill_height)
        total = area / (TRIANGLE * h**2)
        total += _zone_cells(band, m.band_zone * d, m.band_size * d, h, sides=2)
        total += _zone_cells(g.outer_radius, m.surface_zone * d, m.surface_size * d, h, sides=1)
        total += _edge_cells(m.disc_edge_zone * d, m.disc_edge_size * d, h)
        cells = max(1, round(total))
        dofs = round(k**2 * cells / 2) + 1
    return Estimate(cells, dofs, dofs * BYTES_PER_DOF)


def machine_memory() -> int | None:
    """The machine's physical memory in bytes, or None if it cannot be read."""
    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):
        return None


def refusal(scene, what: str = "this run") -> str | None:
    """Why ``scene`` is far outside the cell's physics or this machine (None: it is not). The message gives
    the numbers, the key to change, and --force."""
    g = scene.geometry
    ratio = g.fill_height / g.disc_radius
    if ratio > MAX_HEIGHT_RATIO:
        return (f"geometry.fill_height = {g.fill_height:g} m is H/R_s = {ratio:.3g}, beyond {MAX_HEIGHT_RATIO:g}: "
                f"the band closes below H ~ 0.7 R_s and the grains above only add weight ({estimate(scene)}); "
                "lower geometry.fill_height, or --force to run it anyway")
    size = estimate(scene)
    memory = machine_memory()
    limit = MEMORY_FRACTION * memory if memory else math.inf
    if size.dofs > MAX_DOFS or size.memory_bytes > limit:
        key = "mesh.cells" if scene.mesh.kind == "uniform" else "mesh.size, mesh.band_size and mesh.surface_size"
        machine = f" (this machine has {memory / 1e9:.0f} GB)" if memory else ""
        return (f"{what} is too large: {size}{machine}, beyond {MAX_DOFS:,} dofs or "
                f"{MEMORY_FRACTION:.0%} of the memory; coarsen {key} or lower solver.degree, or --force to run "
                "it anyway")
    return None
