"""Meshes of the radial section [0, R_o] x [0, H], with named boundary groups.

Both builders return a :class:`SectionMesh` whose facet tags carry the groups of ``BOUNDARIES``, so that the
weak form and the analysis address boundaries by name, never by number.
"""

from __future__ import annotations

import math
import signal
import threading
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fem_couette._backend import MPI, dolfinx
from fem_couette.model.laws import fenistein_centre
from fem_couette.model.scene import SceneError

BOUNDARIES = {"bottom_disc": 1, "bottom_ring": 2, "wall": 3, "free_surface": 4, "axis": 5, "inner_wall": 6}


def boundary_names(scene) -> set[str]:
    """The boundary groups a mesh of ``scene`` must have: the bottom's disc and ring, the outer wall, the free
    surface, and the axis (inner_radius = 0) or the inner cylinder."""
    inner = "inner_wall" if scene.geometry.inner_radius > 0 else "axis"
    return {"bottom_disc", "bottom_ring", "wall", "free_surface", inner}


@dataclass
class SectionMesh:
    """A mesh of the radial section with its boundary facets tagged by name (BOUNDARIES)."""
    mesh: dolfinx.mesh.Mesh
    facet_tags: dolfinx.mesh.MeshTags
    boundaries: dict[str, int]

    def facets(self, name: str) -> np.ndarray:
        """The facets of the boundary group ``name`` (e.g. "bottom_disc")."""
        return self.facet_tags.find(self.boundaries[name])


def geometry_nodes(mesh) -> np.ndarray:
    """(cells, nodes) geometry dofmap, in the order of the reference vertices (DOLFINx 0.11: ``dofmaps[0]``;
    0.10: ``dofmap``)."""
    geometry = mesh.geometry
    return geometry.dofmaps[0] if hasattr(type(geometry), "dofmaps") else geometry.dofmap


def affine_maps(mesh, cells: np.ndarray | None = None) -> tuple[np.ndarray, ...]:
    """x = x0 + [e1 e2] X of each (affine) triangle in ``cells`` (all local ones by default): x0, e1, e2 as
    (cells, 2) arrays in (r, z), and det [e1 e2]."""
    nodes = geometry_nodes(mesh) if cells is None else geometry_nodes(mesh)[cells]
    x = mesh.geometry.x[:, :2]
    x0 = x[nodes[:, 0]]
    e1, e2 = x[nodes[:, 1]] - x0, x[nodes[:, 2]] - x0
    return x0, e1, e2, e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]


def geo_file() -> Path:
    """meshes/split_bottom.geo, inside the installed package or beside it in a source checkout."""
    package = Path(__file__).resolve().parents[1]  # fem_couette/
    for candidate in (package / "meshes" / "split_bottom.geo", package.parent / "meshes" / "split_bottom.geo"):
        if candidate.exists():
            return candidate
    raise FileNotFoundError("meshes/split_bottom.geo not found beside the fem_couette package")


def expected_band(disc_radius: float, fill_height: float, n: int = 9, inner_radius: float = 0.0,
                  moving: str = "bottom_disc") -> tuple[np.ndarray, np.ndarray]:
    """A guess of the band path, used only to refine the mesh around it.

    A split bottom: from the disc edge; open (H/R_s < 0.7) towards the surface at R_c = R_s (1 - (H/R_s)^(5/2))
    (Fenistein et al. 2004), closed a quarter ellipse reaching the axis at z = 0.7 R_s (the dome); both agree at
    the transition; with an inner cylinder the path stays outside it. A frictionless bottom: along the wall that
    drives the flow (``moving``: "inner_wall" or "wall", at r = inner_radius or the disc radius's wall).
    """
    t = np.linspace(0.0, 1.0, n)
    if moving != "bottom_disc":
        return np.full(n, inner_radius if moving == "inner_wall" else disc_radius), fill_height * t
    ratio = fill_height / disc_radius
    if ratio < 0.7:
        r_c = disc_radius * fenistein_centre(ratio)
        r = disc_radius - (disc_radius - r_c) * t**1.5
        return np.maximum(r, inner_radius), fill_height * t
    dome = 0.7 * disc_radius
    angle = t * math.pi / 2
    return np.maximum(disc_radius * np.cos(angle), inner_radius), dome * np.sin(angle)


def _expected_guide(scene):
    g = scene.geometry
    if g.bottom == "split":
        return expected_band(g.disc_radius, g.fill_height, inner_radius=g.inner_radius)
    faster_inner = g.inner_radius > 0 and abs(scene.drive.inner_wall_angular_velocity) >= abs(
        scene.drive.wall_angular_velocity)
    return expected_band(g.outer_radius, g.fill_height, inner_radius=g.inner_radius,
                         moving="inner_wall" if faster_inner else "wall")


def guide_path(r: np.ndarray, z: np.ndarray, points: int = 15) -> tuple[np.ndarray, np.ndarray]:
    """A polyline (e.g. a computed band contour) resampled at ``points`` points equally spaced in arc length:
    the spline Gmsh draws through them follows it without the contour's cell-scale kinks."""
    r, z = np.asarray(r, dtype=float), np.asarray(z, dtype=float)
    arc = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(r), np.diff(z)))])
    s = np.linspace(0.0, arc[-1], points)
    return np.interp(s, arc, r), np.interp(s, arc, z)


def _mesh_with_gmsh(scene, guides) -> None:
    """meshes/split_bottom.geo with the scene's numbers, meshed in Gmsh's current model (rank 0's work)."""
    import gmsh

    g, d, m = scene.geometry, scene.material.grain_diameter, scene.mesh
    numbers = {
        "Ri": g.inner_radius, "Rs": g.disc_radius, "Ro": g.outer_radius, "H": g.fill_height,
        "h": m.size * d, "h_edge": m.disc_edge_size * d, "edge_zone": m.disc_edge_zone * d,
        "h_band": m.band_size * d, "band_zone": m.band_zone * d,
        "h_surface": m.surface_size * d, "surface_zone": m.surface_zone * d,
    }
    for key, value in numbers.items():
        gmsh.parser.setNumber(key, [float(value)])
    for name, (band_r, band_z) in zip(("band", "band2"), guides):
        gmsh.parser.setNumber(f"{name}_r", [float(v) for v in band_r])
        gmsh.parser.setNumber(f"{name}_z", [float(v) for v in band_z])
    gmsh.merge(str(geo_file()))
    gmsh.model.mesh.generate(2)


def _start_gmsh(gmsh) -> None:
    """Gmsh initialised once per process, silent, and with SIGPIPE ignored again: its initialisation resets
    SIGPIPE to the default action, and a closed standard output (``| head``) or a write to a child that had
    died then killed the process (exit 141) instead of raising BrokenPipeError, as Python's default does."""
    if not gmsh.isInitialized():
        gmsh.initialize(interruptible=False)
        if threading.current_thread() is threading.main_thread():
            signal.signal(signal.SIGPIPE, signal.SIG_IGN)
    gmsh.option.setNumber("General.Terminal", 0)


def write_graded_msh(scene, path: Path) -> Path:
    """The scene's built-in graded mesh as a Gmsh .msh file (a start for a mesh of your own: mesh.file)."""
    import gmsh

    _start_gmsh(gmsh)
    gmsh.clear()
    _mesh_with_gmsh(scene, [_expected_guide(scene)])
    gmsh.write(str(path))
    gmsh.clear()
    return Path(path)


def graded_mesh(scene, comm=MPI.COMM_WORLD, guides: list[tuple[np.ndarray, np.ndarray]] | None = None
                ) -> SectionMesh:
    """Gmsh mesh from meshes/split_bottom.geo, sizes from ``scene.mesh`` (in grain diameters).

    ``guides``: one or two band paths (r, z in metres, at most 99 points each) refined to ``band_size``;
    by default ``expected_band``. Only rank 0's guides are used.
    """
    import gmsh

    guides = guides or [_expected_guide(scene)]
    if not 1 <= len(guides) <= 2 or any(not 2 <= len(r) <= 99 for r, _ in guides):
        raise ValueError(f"graded_mesh takes one or two band guides of 2-99 points, not {[len(r) for r, _ in guides]}")
    _start_gmsh(gmsh)
    gmsh.clear()
    if comm.rank == 0:
        _mesh_with_gmsh(scene, guides)
    data = dolfinx.io.gmsh.model_to_mesh(gmsh.model, comm, 0, gdim=2)
    gmsh.clear()
    groups = {name: group.tag for name, group in data.physical_groups.items() if group.dim == 1}
    assert set(groups) == boundary_names(scene), groups
    data.facet_tags.name = "boundaries"
    return SectionMesh(data.mesh, data.facet_tags, groups)


def uniform_mesh(scene, comm=MPI.COMM_WORLD) -> SectionMesh:
    """Structured n_r x n_z grid of [inner_radius, outer_radius] x [0, fill_height], each rectangle cut into two
    triangles."""
    g = scene.geometry
    n_r, n_z = scene.mesh.cells
    mesh = dolfinx.mesh.create_rectangle(
        comm, [np.array([g.inner_radius, 0.0]), np.array([g.outer_radius, g.fill_height])], [n_r, n_z],
        dolfinx.mesh.CellType.triangle, diagonal=dolfinx.mesh.DiagonalType.right)
    tags = tag_boundaries(mesh, g.disc_radius, g.outer_radius, g.fill_height, g.inner_radius)
    return SectionMesh(mesh, tags, {name: BOUNDARIES[name] for name in boundary_names(scene)})


def tag_boundaries(mesh, disc_radius: float, outer_radius: float, fill_height: float,
                   inner_radius: float = 0.0) -> dolfinx.mesh.MeshTags:
    """Facet tags of BOUNDARIES located by facet midpoints (r = inner_radius: the axis if 0, else the inner
    cylinder)."""
    tdim = mesh.topology.dim
    mesh.topology.create_connectivity(tdim - 1, tdim)
    tol = 1e-10 * outer_radius
    markers = {
        "bottom_disc": lambda x: np.isclose(x[1], 0, atol=tol) & (x[0] <= disc_radius + tol),
        "bottom_ring": lambda x: np.isclose(x[1], 0, atol=tol) & (x[0] >= disc_radius - tol),
        "wall": lambda x: np.isclose(x[0], outer_radius, atol=tol),
        "free_surface": lambda x: np.isclose(x[1], fill_height, atol=tol),
        "inner_wall" if inner_radius > 0 else "axis": lambda x: np.isclose(x[0], inner_radius, atol=tol),
    }
    facets = dolfinx.mesh.exterior_facet_indices(mesh.topology)
    midpoints = dolfinx.mesh.compute_midpoints(mesh, tdim - 1, facets).T
    values = np.zeros(len(facets), dtype=np.int32)
    for name, marker in markers.items():  # later groups win at corners; midpoints never sit at corners
        values[marker(midpoints)] = BOUNDARIES[name]
    keep = values > 0
    order = np.argsort(facets[keep])
    tags = dolfinx.mesh.meshtags(mesh, tdim - 1, facets[keep][order], values[keep][order])
    tags.name = "boundaries"
    return tags


def file_mesh(scene, comm=MPI.COMM_WORLD) -> SectionMesh:
    """A mesh of your own: ``mesh.file``, a Gmsh .msh (read as it is) or .geo (meshed in 2D), whose physical
    curves name the boundaries (boundary_names) and whose section is the scene's [R_i, R_o] x [0, H]. A missing
    group or another section is a SceneError naming it (raised on every rank)."""
    import gmsh

    path = Path(scene.mesh.file)
    error = None
    _start_gmsh(gmsh)
    gmsh.clear()
    if comm.rank == 0:
        try:
            if not path.is_file():
                raise SceneError(f"mesh.file = {str(path)!r}: not found")
            if path.suffix == ".geo":
                gmsh.onelab.clear()  # a .geo's DefineConstant would take an earlier file's value of a same name
                gmsh.merge(str(path))
                gmsh.model.mesh.generate(2)
            else:
                gmsh.open(str(path))
            names = {gmsh.model.getPhysicalName(dim, tag) for dim, tag in gmsh.model.getPhysicalGroups(1)}
            missing = sorted(boundary_names(scene) - names)
            if missing:
                raise SceneError(f"mesh.file = {str(path)!r}: no physical curve {missing[0]!r} (it has "
                                 f"{', '.join(sorted(names)) or 'none'}; a mesh of this cell needs "
                                 f"{', '.join(sorted(boundary_names(scene)))})")
            if not gmsh.model.getPhysicalGroups(2):
                raise SceneError(f"mesh.file = {str(path)!r}: no physical surface (the grains)")
        except SceneError as err:
            error = err
        except Exception as err:  # noqa: BLE001 - Gmsh's own errors: a file it cannot read
            error = SceneError(f"mesh.file = {str(path)!r}: Gmsh cannot read it ({err})")
    error = comm.bcast(error, root=0)
    if error is not None:
        gmsh.clear()
        raise error
    data = dolfinx.io.gmsh.model_to_mesh(gmsh.model, comm, 0, gdim=2)
    gmsh.clear()
    groups = {name: group.tag for name, group in data.physical_groups.items() if group.dim == 1}
    x = data.mesh.geometry.x
    lo = [comm.allreduce(float(x[:, k].min(initial=np.inf)), op=MPI.MIN) for k in (0, 1)]
    hi = [comm.allreduce(float(x[:, k].max(initial=-np.inf)), op=MPI.MAX) for k in (0, 1)]
    g = scene.geometry
    want = ([g.inner_radius, 0.0], [g.outer_radius, g.fill_height])
    if not np.allclose([lo, hi], want, rtol=1e-6, atol=1e-9 * g.outer_radius):
        raise SceneError(f"mesh.file = {str(path)!r}: its section is r in [{lo[0]:g}, {hi[0]:g}], z in "
                         f"[{lo[1]:g}, {hi[1]:g}] m, the scene's [{want[0][0]:g}, {want[1][0]:g}] x "
                         f"[0, {want[1][1]:g}] m")
    data.facet_tags.name = "boundaries"
    return SectionMesh(data.mesh, data.facet_tags, {name: groups[name] for name in boundary_names(scene)})


def build_mesh(scene, comm=MPI.COMM_WORLD) -> SectionMesh:
    """The scene's mesh: mesh.file if given, else graded (Gmsh, along the expected band) or uniform."""
    if scene.mesh.file:
        return file_mesh(scene, comm)
    return graded_mesh(scene, comm) if scene.mesh.kind == "graded" else uniform_mesh(scene, comm)
