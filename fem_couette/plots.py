"""Pictures of a solution: the Omega field of the radial section (pyvista, off-screen)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np


def omega_map(r: np.ndarray, z: np.ndarray, field: np.ndarray, scene, path: Path, contours=None) -> Path:
    """PNG of Omega / Omega_0 on the (r/R_s, z/R_s) section, with the band contour(s) drawn in white."""
    os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")  # no X server needed
    import pyvista as pv

    Rs = scene.geometry.disc_radius
    omega0 = scene.drive.disc_angular_velocity
    rr, zz = np.meshgrid(r / Rs, z / Rs)
    section = pv.StructuredGrid(rr, zz, np.zeros_like(rr))
    section.point_data["Omega/Omega_0"] = (field / omega0).ravel(order="F")
    plotter = pv.Plotter(off_screen=True, window_size=(1200, int(1200 * max(0.35, z[-1] / r[-1])) + 200))
    plotter.add_mesh(section, scalars="Omega/Omega_0", cmap="viridis", clim=(0, 1), lighting=False,
                     scalar_bar_args={"title": "Omega / Omega_0", "vertical": False})
    for line in contours or []:
        if len(line["r/R_s"]) > 1:
            pts = np.column_stack([line["r/R_s"], line["z/R_s"], np.full(len(line["r/R_s"]), 1e-3)])
            plotter.add_mesh(pv.lines_from_points(pts), color="white", line_width=3)
    plotter.add_text(f"{scene.name}: H/R_s = {scene.geometry.fill_height / Rs:.3f}, "
                     f"Omega_0 = {omega0:g} rad/s", font_size=10)
    plotter.show_bounds(xtitle="r / R_s", ytitle="z / R_s", location="outer", font_size=10)
    plotter.view_xy()
    plotter.screenshot(str(path))
    plotter.close()
    return path
