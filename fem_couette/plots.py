"""Pictures of a solution: the Omega field of the radial section (pyvista, off-screen)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np


MAX_ASPECT = 3.0  # picture height / width, beyond which a section is drawn smaller


def omega_map(r: np.ndarray, z: np.ndarray, field: np.ndarray, scene, path: Path, contours=None) -> Path:
    """PNG of Omega / Omega_0 on the (r/R_s, z/R_s) section, with the band contour(s) drawn in white."""
    os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")  # no X server needed
    import pyvista as pv

    Rs = scene.geometry.disc_radius
    omega0 = scene.drive.disc_angular_velocity
    rr, zz = np.meshgrid(r / Rs, z / Rs)
    section = pv.StructuredGrid(rr, zz, np.zeros_like(rr))
    section.point_data["Omega/Omega_0"] = (field / omega0).ravel(order="F")
    # a tall section is drawn smaller rather than in a taller picture: at most 1200 x 3800 pixels
    aspect = min(max(0.35, z[-1] / r[-1]), MAX_ASPECT)
    plotter = pv.Plotter(off_screen=True, window_size=(1200, int(1200 * aspect) + 200))
    plotter.add_mesh(section, scalars="Omega/Omega_0", cmap="viridis", clim=(0, 1), lighting=False,
                     scalar_bar_args={"title": "Omega / Omega_0", "vertical": False})
    for line in contours or []:
        if len(line["r/R_s"]) > 1:
            pts = np.column_stack([line["r/R_s"], line["z/R_s"], np.full(len(line["r/R_s"]), 1e-3)])
            plotter.add_mesh(pv.lines_from_points(pts), color="white", line_width=3)
    plotter.add_text(f"{scene.name}: H/R_s = {scene.geometry.fill_height / Rs:.3f}, "
                     f"Omega_0 = {omega0:g} rad/s", font_size=10)
    plotter.show_bounds(xtitle="r / R_s", ytitle="z / R_s", location="outer", font_size=10, fmt="%.2f")  # %.1f mislabelled 0.375 as 0.4
    plotter.view_xy()
    plotter.screenshot(str(path))
    plotter.close()
    return path


def convergence_plot(study, path: Path) -> Path:
    """Error of each quantity of interest against dofs, one line per degree, with the fitted log-log slope
    (error ~ dofs^-s, i.e. h^(2s) in 2D)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .convergence import QUANTITIES

    names = [n for n in QUANTITIES if any(r.get(f"{n}_error") for r in study.rows)]
    fig, axes = plt.subplots(1, max(1, len(names)), figsize=(3.2 * max(1, len(names)), 3.2), squeeze=False)
    for ax, name in zip(axes[0], names):
        for method, degree in sorted({(r.get("method", "h"), r["degree"]) for r in study.rows}, reverse=True):
            rows = [r for r in study.rows if r["degree"] == degree and r.get("method", "h") == method
                    and r.get(f"{name}_error")]
            if not rows:
                continue
            dofs = np.array([r["dofs"] for r in rows], dtype=float)
            err = np.array([r[f"{name}_error"] for r in rows])
            label = f"P{degree}" + (" adaptive" if method == "adaptive" else "")
            if len(rows) >= 2:
                slope = -np.polyfit(np.log(dofs), np.log(err), 1)[0]
                label += f" (slope {slope:.2f})"
            ax.loglog(dofs, err, "o-", label=label)
        ref = study.reference[name]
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
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import PolyCollection

    from ._backend import dolfinx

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
