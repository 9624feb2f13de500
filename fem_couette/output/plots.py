"""Pictures of a solution and of studies (matplotlib, Agg): the Omega field of the radial section, the
convergence of the quantities of interest, the adapted meshes."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from fem_couette._backend import dolfinx
from fem_couette.interrupts import interrupt_deferred
from fem_couette.model.scene import drive_scale, walls
from fem_couette.output import painter

MAX_ASPECT = painter.MAX_ASPECT  # picture height / width of the section, beyond which it is drawn narrower


def _pyplot():
    """matplotlib's pyplot on the Agg backend (no screen), imported with signals held: an interrupt inside the
    import of an extension module can leave it half-initialised (a segfault at exit, seen with VTK)."""

    with interrupt_deferred():
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    return plt


def omega_spec(r: np.ndarray, z: np.ndarray, field: np.ndarray, scene, contours=None) -> dict:
    """What the picture of Omega on the r x z samples shows, as plain data (output.painter.draw_omega_map):
    Omega / Omega_max (the fastest wall's rate) on (r/R_s, z/R_s), the band contours (the lines where Omega is
    the mean of the neighbouring rigid rotations, analysis.qoi.quantities) and every moving wall."""
    g = scene.geometry
    Rs = g.disc_radius
    scale = drive_scale(scene)
    velocities = walls(scene)
    ri, ro, top = g.inner_radius / Rs, g.outer_radius / Rs, g.fill_height / Rs
    where = {"bottom_disc": ([ri, 1], [0, 0]), "bottom_ring": ([1, ro], [0, 0]), "wall": ([ro, ro], [0, top]),
             "inner_wall": ([ri, ri], [0, top])}
    labels = {"bottom_disc": "disc", "bottom_ring": "ring", "wall": "outer wall", "inner_wall": "inner cylinder"}
    return {
        "x": np.asarray(r) / Rs, "y": np.asarray(z) / Rs, "field": np.asarray(field) / scale,
        "low": min(0.0, min(velocities.values()) / scale),
        "contours": [(np.asarray(line["r/R_s"]), np.asarray(line["z/R_s"])) for line in (contours or [])],
        "walls": [(where[name], f"{labels[name]}, {velocity:g} rad/s") for name, velocity in velocities.items()
                  if velocity != 0],
        "title": f"{scene.name}: H/R_s = {top:.3f}",
    }


def omega_map(r: np.ndarray, z: np.ndarray, field: np.ndarray, scene, path: Path, contours=None) -> Path:
    """PNG of Omega / Omega_max on the (r/R_s, z/R_s) section (omega_spec), with the band contour(s) in white
    and every moving wall in red. At most 1120 x 3400 pixels, whatever the scene."""
    painter.draw_omega_map(omega_spec(r, z, field, scene, contours), path)
    return path


def convergence_plot(rows: list[dict], reference: dict, names, path: Path) -> Path:
    """Error of each quantity of interest against dofs, one line per degree, with the fitted log-log slope
    (error ~ dofs^-s, i.e. h^(2s) in 2D). ``rows``: one per solve (degree, method, dofs, NAME_error);
    ``reference``: NAME -> {value, source}; ``names``: the quantities, in order."""
    plt = _pyplot()
    all_rows = rows
    names = [n for n in names if any(r.get(f"{n}_error") for r in all_rows)]
    fig, axes = plt.subplots(1, max(1, len(names)), figsize=(3.2 * max(1, len(names)), 3.2), squeeze=False)
    for ax, name in zip(axes[0], names):
        for method, degree in sorted({(r.get("method", "h"), r["degree"]) for r in all_rows}, reverse=True):
            series = [r for r in all_rows if r["degree"] == degree and r.get("method", "h") == method
                      and r.get(f"{name}_error")]
            if not series:
                continue
            dofs = np.array([r["dofs"] for r in series], dtype=float)
            err = np.array([r[f"{name}_error"] for r in series])
            label = f"P{degree}" + (" adaptive" if method == "adaptive" else "")
            if len(series) >= 2:
                slope = -np.polyfit(np.log(dofs), np.log(err), 1)[0]
                label += f" (slope {slope:.2f})"
            ax.loglog(dofs, err, "o-", label=label)
        ref = reference[name]
        ax.set_title(f"{name}\nref {ref['value']:.5g} ({ref['source']})", fontsize=8)
        ax.set_xlabel("degrees of freedom")
        ax.legend(fontsize=7)
    axes[0][0].set_ylabel("|q - q_ref|")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def adapted_meshes(sections, path, scene=None, comm=None):
    """The meshes of an adaptive loop side by side (r/R_s, z/R_s); in parallel, every rank's cells."""
    plt = _pyplot()
    from matplotlib.collections import PolyCollection


    scale = scene.geometry.disc_radius if scene is not None else 1.0
    panels = []
    for section in sections:
        mesh = section.mesh
        n = mesh.topology.index_map(2).size_local
        nodes = dolfinx.mesh.entities_to_geometry(mesh, 2, np.arange(n, dtype=np.int32))[:, :3]
        triangles = mesh.geometry.x[nodes][:, :, :2] / scale
        gathered = mesh.comm.gather(triangles, root=0)
        panels.append(None if gathered is None else (np.concatenate(gathered),
                                                    mesh.topology.index_map(2).size_global))
    if sections[0].mesh.comm.rank != 0:
        return path
    fig, axes = plt.subplots(1, len(panels), figsize=(3.0 * len(panels), 2.6), squeeze=False, sharey=True)
    for k, (ax, (triangles, cells)) in enumerate(zip(axes[0], panels)):
        ax.add_collection(PolyCollection(triangles, facecolor="none", edgecolor="k", linewidth=0.15))
        ax.autoscale()
        ax.set_aspect("equal")
        ax.set_title(f"step {k}: {cells} cells", fontsize=8)
        ax.set_xlabel("r / R_s")
    axes[0][0].set_ylabel("z / R_s")
    fig.tight_layout()
    fig.savefig(path, dpi=160)
    plt.close(fig)
    return path


BOUNDARY_COLOURS = {"bottom_disc": "C3", "bottom_ring": "C0", "wall": "C2", "inner_wall": "C1",
                    "free_surface": "C9", "axis": "0.4"}


def boundary_roles(scene) -> dict[str, str]:
    """What each boundary group of the scene's section is: a wall's angular velocity (no-slip), stress-free
    (a frictionless bottom, the free surface) or the axis (symmetry)."""
    moving = walls(scene)
    roles = {}
    for name in ("bottom_disc", "bottom_ring", "wall", "inner_wall", "axis", "free_surface"):
        if name in moving:
            roles[name] = f"Omega = {moving[name]:g} rad/s"
        elif name.startswith("bottom_"):
            roles[name] = "frictionless (stress-free)"
        elif name == "free_surface":
            roles[name] = f"stress-free, P = {scene.physics.surface_pressure:g} Pa"
        elif name == "axis" and scene.geometry.inner_radius == 0:
            roles[name] = "symmetry, Omega r = 0"
    return roles


def cell_section(section, scene, path: Path, title: str | None = None) -> Path:
    """PNG of the radial section (r, z in mm) with its mesh and each named boundary group (mesh.BOUNDARIES)
    in its own colour, labelled with its name and role (``boundary_roles``). Collective; rank 0 draws."""
    plt = _pyplot()
    from matplotlib.collections import LineCollection, PolyCollection

    mesh = section.mesh
    n = mesh.topology.index_map(2).size_local
    nodes = dolfinx.mesh.entities_to_geometry(mesh, 2, np.arange(n, dtype=np.int32))[:, :3]
    triangles = mesh.comm.gather(mesh.geometry.x[nodes][:, :, :2] * 1e3, root=0)
    groups = {}
    for name in section.boundaries:
        facets = section.facets(name)
        ends = dolfinx.mesh.entities_to_geometry(mesh, 1, facets.astype(np.int32))[:, :2]
        groups[name] = mesh.comm.gather(mesh.geometry.x[ends][:, :, :2] * 1e3, root=0)
    if mesh.comm.rank != 0:
        return path
    g = scene.geometry
    width, height = (g.outer_radius - g.inner_radius) * 1e3, g.fill_height * 1e3
    fig, ax = plt.subplots(figsize=(5.0, 0.9 + 4.0 * min(max(height / width, 0.25), 1.6)))
    ax.add_collection(PolyCollection(np.concatenate(triangles), facecolor="0.96", edgecolor="0.6",
                                     linewidth=0.2))
    roles = boundary_roles(scene)
    for name, segments in sorted(groups.items(), key=lambda item: list(BOUNDARY_COLOURS).index(item[0])):
        ax.add_collection(LineCollection(np.concatenate(segments), colors=BOUNDARY_COLOURS[name], linewidths=3,
                                         label=f"{name}: {roles.get(name, '')}"))
    ax.autoscale()
    ax.margins(0.04)
    ax.set_aspect("equal")
    ax.set(xlabel="r (mm)", ylabel="z (mm)", title=title or scene.name)
    ax.legend(fontsize=7, loc="center left", bbox_to_anchor=(1.02, 0.5), frameon=False)
    fig.savefig(path, dpi=130, bbox_inches="tight")
    plt.close(fig)
    return Path(path)
