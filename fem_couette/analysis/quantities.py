"""One record of the quantities of interest of a solve, flat, each field with its unit and definition.

Every table of results is made of these fields: a sweep's rows, a convergence study's rows, a spin-up's
history, the hard cases, results.json's ``quantities`` (with its ``units`` block). The detailed analysis
(band contours, the bands below the surface) stays in the ``qoi`` dictionary of analysis.qoi.quantities.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

SCHEMA_VERSION = 2  # of results.json: 2 added quantities, units and files


def _q(unit: str, definition: str):
    return field(default=None, metadata={"unit": unit, "definition": definition})


@dataclass(frozen=True)
class Quantities:
    """The quantities of interest of one solution (None where a flow has none: no surface band when closed)."""

    precession: float | None = _q("1", "omega_p = 1 - Omega(0, H) / Omega_0, the precession of the top (Jop's cell; "
                                  "(Omega_disc - Omega(0, H)) / (Omega_disc - Omega_ring) in general; none without "
                                  "an axis)")
    regime: str | None = _q("", "open (omega_p < 0.03), closed (omega_p > 0.97) or intermediate; with an inner "
                            "cylinder, by the surface at the cylinder (analysis.qoi)")
    omega_top: float | None = _q("rad/s", "Omega(0, H), the rotation of the top of the axis (none without one)")
    surface_centre: float | None = _q("R_s", "r_c of the fit Omega/Omega_0 = 1/2 + 1/2 erf((r_c - r)/W) on the "
                                      "free surface (not for closed flows)")
    surface_width: float | None = _q("R_s", "W of the same fit")
    axis_centre: float | None = _q("R_s", "z_c of the same fit along the axis in z (not for open flows); where "
                                   "Omega/Omega_0 stays above 1/2 up to the free surface (a top that precesses "
                                   "slowly), z_c > H: the fit's 1/2 crossing, extrapolated above the surface")
    axis_width: float | None = _q("R_s", "W of the fit along the axis")
    torque: float | None = _q("N m", "the torque the driving wall (the disc of a split bottom, else the fastest "
                              "wall) exerts on the grains, 2 pi F(Omega; w_wall), the reaction of its Dirichlet "
                              "condition")
    torque_boundary: float | None = _q("N m", "the same from the stress on that wall, 2 pi int eta r^3 dOmega/dn dl")
    torque_normalised: float | None = _q("1", "torque / (2 pi mu_s P_bottom R_s^3), P_bottom = phi rho_s g H + "
                                         "p_surface")
    torque_ring: float | None = _q("N m", "the reaction torque of the bottom ring (a split bottom)")
    torque_wall: float | None = _q("N m", "the reaction torque of the outer wall")
    torque_inner_wall: float | None = _q("N m", "the reaction torque of the inner cylinder (inner_radius > 0)")
    height_ratio: float | None = _q("1", "H / R_s")

    @classmethod
    def from_qoi(cls, qoi: dict | None, scene=None) -> Quantities:
        """From the detailed analysis (analysis.qoi.quantities, with the torques of solvers.steady.torques)."""
        height = scene.geometry.fill_height / scene.geometry.disc_radius if scene is not None else None
        if not qoi:
            return cls(height_ratio=height)
        surface, axis = qoi.get("surface_band") or {}, qoi.get("axis_band") or {}
        torque, each = qoi.get("torque") or {}, qoi.get("torques") or {}
        return cls(precession=qoi.get("precession"), regime=qoi.get("regime"), omega_top=qoi.get("omega_top"),
                   surface_centre=surface.get("centre/R_s"), surface_width=surface.get("width/R_s"),
                   axis_centre=axis.get("centre/R_s"), axis_width=axis.get("width/R_s"),
                   torque=torque.get("reaction"), torque_boundary=torque.get("boundary"),
                   torque_normalised=torque.get("normalised"), torque_ring=each.get("bottom_ring"),
                   torque_wall=each.get("wall"), torque_inner_wall=each.get("inner_wall"), height_ratio=height)

    def row(self) -> dict:
        """The record as a plain dict, the fields' names as keys."""
        return dataclasses.asdict(self)


NAMES = tuple(f.name for f in dataclasses.fields(Quantities))
UNITS = {f.name: f.metadata["unit"] for f in dataclasses.fields(Quantities)}


def units_table() -> str:
    """The fields of Quantities as a markdown table (name, unit, definition), for the documentation."""
    lines = ["| quantity | unit | definition |", "|---|---|---|"]
    lines += [f"| `{f.name}` | {f.metadata['unit'] or '-'} | {f.metadata['definition']} |"
              for f in dataclasses.fields(Quantities)]
    return "\n".join(lines)


def text(value, spec: str = ".4f") -> str:
    """A quantity for a progress line: formatted, or "n/a" where the flow has none (no axis, no band)."""
    return "n/a" if value is None else format(value, spec)
