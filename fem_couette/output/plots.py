"""Pictures of a solution and of studies (matplotlib, Agg): the Omega field of the radial section, the
convergence of the quantities of interest, the adapted meshes."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from fem_couette._backend import dolfinx
from fem_couette.interrupts import interrupt_deferred

MAX_ASPECT = 3.0  # picture height / width of the section, beyond which a tall section is drawn narrower
WIDTH_INCHES, DPI = 7.0, 160  # 1120 pixels wide


def _pyplot():
    """matplotlib's pyplot on the Agg backend (no screen), imported with signals held: an interrupt inside the
    import of an extension module can leave it half-initialised (a segfault at exit, seen with VTK)."""

    with interrupt_deferred():
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    return plt


def omega_map(r: np.ndarray, z: np.ndarray, field: np.ndarray, scene, path: Path, contours=None) -> Path:
    """PNG of Omega / Omega_0 on the (r/R_s, z/R_s) section, with the band contour(s) in white: the lines where
    Omega is the mean of the neighbouring rigid rotations (analysis.band_contours). The disc (0 <= r <= R_s)
    is marked under the section. At most 1120 x 3400 pixels, whatever the scene."""
    plt = _pyplot()
    from matplotlib.ticker import MaxNLocator

    Rs = scene.geometry.disc_radius
    omega0 = scene.drive.disc_angular_velocity
    x, y = r / Rs, z / Rs
    aspect = min(max(y[-1] / x[-1], 0.2), MAX_ASPECT)
    fig, ax = plt.subplots(figsize=(WIDTH_INCHES, 0.9 * WIDTH_INCHES * aspect + 1.4), layout="constrained")
    dx, dy = (x[1] - x[0]) / 2, (y[1] - y[0]) / 2  # the samples are cell centres of the image: a uniform grid
    image = ax.imshow(field / omega0, origin="lower", extent=(x[0] - dx, x[-1] + dx, y[0] - dy, y[-1] + dy),
                      interpolation="bilinear", cmap="viridis", vmin=0.0, vmax=1.0)
    for k, line in enumerate(contours or []):
        if len(line["r/R_s"]) > 1:
            ax.plot(line["r/R_s"], line["z/R_s"], color="white", lw=2.0,
                    label="band: Omega at the mean of the rigid zones" if k == 0 else None)
    ax.plot([0, 1], [0, 0], color="tab:red", lw=6, solid_capstyle="butt", clip_on=False,
            label=f"disc, Omega_0 = {omega0:g} rad/s")
    ax.set_xlim(x[0], x[-1])
    ax.set_ylim(y[0], y[-1])
    ax.set_aspect("equal" if y[-1] / x[-1] <= MAX_ASPECT else "auto")
    for axis in (ax.xaxis, ax.yaxis):
        axis.set_major_locator(MaxNLocator(nbins=6, steps=[1, 2, 2.5, 5, 10]))
    ax.set_xlabel("r / R_s", fontsize=12)
    ax.set_ylabel("z / R_s", fontsize=12)
    ax.tick_params(labelsize=11)
    ax.set_title(f"{scene.name}: H/R_s = {scene.geometry.fill_height / Rs:.3f}", fontsize=12)
    ax.legend(loc="upper right", fontsize=9, framealpha=0.85)
    bar = fig.colorbar(image, ax=ax, orientation="horizontal", fraction=0.08, pad=0.02, aspect=40)
    bar.set_label("Omega / Omega_0", fontsize=12)
    bar.set_ticks([0, 0.25, 0.5, 0.75, 1.0])
    bar.ax.tick_params(labelsize=11)
    fig.savefig(path, dpi=DPI, pil_kwargs={"compress_level": 1})  # zlib level 6 took 0.23 s, 1 takes 0.03 s
    plt.close(fig)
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
