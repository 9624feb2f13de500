"""What `fem-couette reproduce` computes: the paper's claims (PAPER), the sweeps of the full and the quick
plan, the base scene (the paper's model), the R_s-scaled scenes and the changes tested as causes."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from fem_couette.model.scene import Scene, load_scene, replace

PAPER = {  # Jop (2008) as summarised in ../shared/REFERENCES.md
    "transition_height": 0.70, "exponent": 0.38, "open_case": 105 / 180, "transition_case": 126.5 / 180,
    "closed_case": 130 / 180,
}


FIG2D_HEIGHTS = [0.39, 0.5, 0.59, 0.63, 0.66, 0.700, 0.706, 0.714, 0.73, 0.78, 0.84]


OPEN_HEIGHTS = [h for h in FIG2D_HEIGHTS if h < 0.68]  # the paper's open cases: surface widths at both rates


HYSTERESIS_FROM = 0.6  # decreasing sweeps start above the open regime (the Coulomb coexistence is 0.70-0.74)


def height_grid(a: float, b: float, step: float) -> list[float]:
    """H/R_s from a to b by step, b included, rounded to the decimals they stand for."""
    return [round(v, 6) for v in np.arange(a, b + step / 2, step)]


@dataclass
class Plan:
    """What the reproduction runs. ``levels``: refinement levels (h / 2^level) of the error bars."""

    heights: list[float]
    refined_heights: dict[float, list[float]]  # per rate: H/R_s of the refined (h/2) sweep
    width_rates: list[float]
    limit_rates: list[float]
    levels: tuple[int, ...] = (0, 1)
    rates: tuple[float, float] = (0.16, 3.2)
    base_changes: dict = field(default_factory=dict)
    paper_grid: bool = True
    map_level: int = 1

    @classmethod
    def full(cls) -> Plan:
        """The full plan of the committed paper/."""
        return cls(heights=sorted(set(height_grid(0.39, 0.66, 0.03) + height_grid(0.68, 0.76, 0.005) + [0.78, 0.81, 0.84])),
                   refined_heights={0.16: height_grid(0.70, 0.75, 0.005), 3.2: height_grid(0.60, 0.84, 0.02)},
                   width_rates=[0.01, 0.03, 0.1, 0.16, 0.3, 1.0, 3.2], limit_rates=[1e-3])

    @classmethod
    def quick(cls) -> Plan:
        """Coarse P1 mesh, one level: the qualitative results in well under 3 minutes (CI)."""
        return cls(heights=[0.5, 0.62, 0.68, 0.70, 0.72, 0.74, 0.78, 0.84], refined_heights={},
                   width_rates=[0.05, 0.16, 0.5, 1.6], limit_rates=[], levels=(0,), paper_grid=False, map_level=0,
                   base_changes={"mesh.size": 16.0, "mesh.disc_edge_size": 2.0, "mesh.band_size": 8.0,
                                 "mesh.surface_size": 8.0, "solver.degree": 1})


def base_scene(plan: Plan) -> Scene:
    """The paper's model: the default scene (R_s = 180 d, glass beads, 0.16 rad/s) with the centripetal term."""
    return load_scene(None, {"name": "reproduce", "physics.centripetal_pressure": True, **plan.base_changes})


def height_of(scene: Scene, ratio: float) -> float:
    """The fill height of H/R_s = ``ratio`` in the scene's cell."""
    return ratio * scene.geometry.disc_radius


def exponent_causes(base: Scene) -> dict[str, dict]:
    """Changes that could move the width exponent: the regularisation, the wall, the volume fraction, the
    centripetal term (the paper's model has it; it broadens the band at high rates), the paper's grid."""
    return {"eps_1e-5": {"physics.regularisation_size": 1e-5},
            "R_o_1.25": {"geometry.outer_radius": 1.25 * base.geometry.disc_radius},
            "phi_0.62": {"material.volume_fraction": 0.62},
            "no_centripetal": {"physics.centripetal_pressure": False},
            "paper_grid": {"mesh.kind": "uniform", "mesh.cells": [72, 72], "solver.degree": 1}}


def scaled(scene: Scene, factor: float, rate: float, centripetal: bool) -> Scene:
    """The scene with every length except d multiplied by ``factor`` and Omega_0 by factor^(1/2)."""
    g, m = scene.geometry, scene.mesh
    changes = {"geometry.disc_radius": g.disc_radius * factor, "geometry.outer_radius": g.outer_radius * factor,
               "geometry.fill_height": 0.5 * g.disc_radius * factor,
               "drive.disc_angular_velocity": rate * math.sqrt(factor), "physics.centripetal_pressure": centripetal}
    if m.kind == "graded":
        changes.update({f"mesh.{k}": getattr(m, k) * factor for k in
                        ("size", "disc_edge_size", "disc_edge_zone", "band_size", "band_zone", "surface_size",
                         "surface_zone")})
    return replace(scene, **changes)
