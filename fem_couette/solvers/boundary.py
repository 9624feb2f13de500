"""The walls' Dirichlet data, their indicators and the torque scale, shared by the local and the non-local
steady solvers."""

from __future__ import annotations

import math

import numpy as np

from fem_couette._backend import JIT_OPTIONS, MPI, dolfinx, ufl
from fem_couette.discretisation.mesh import SectionMesh
from fem_couette.model import forms as weakform
from fem_couette.model.scene import Scene, walls


def wall_values(V, section: SectionMesh, velocities: dict[str, float], geometry) -> tuple[dolfinx.fem.Function,
                                                                                       np.ndarray]:
    """Dirichlet data on the walls named in ``velocities`` (model.scene.walls: bottom_disc, bottom_ring, wall,
    inner_wall) and the dofs they hold.

    Each dof takes the velocity of the wall it lies on, by position (the same on every rank). Where two walls
    meet, the velocity jumps: the corner node takes the mean of the two (the split point r = R_s gets
    (disc + ring) / 2), the choice that makes the discrete torques on the two parts symmetric (their reactions
    sum to the total, tests/test_cells.py). With unit velocity on one wall and 0 elsewhere, the result is that
    wall's indicator for its reaction torque.
    """
    g = geometry
    tol = 1e-9 * g.outer_radius
    v = {name: velocities.get(name, 0.0) for name in ("bottom_disc", "bottom_ring", "wall", "inner_wall")}

    def value(x):
        r, z = x[0], x[1]
        on_bottom = np.isclose(z, 0.0, atol=tol) if "bottom_disc" in velocities else np.zeros_like(r, dtype=bool)
        on_outer = np.isclose(r, g.outer_radius, atol=tol) if "wall" in velocities else np.zeros_like(r, dtype=bool)
        on_inner = (np.isclose(r, g.inner_radius, atol=tol) if "inner_wall" in velocities
                    else np.zeros_like(r, dtype=bool))
        bottom = np.where(r < g.disc_radius - tol, v["bottom_disc"],
                          np.where(r > g.disc_radius + tol, v["bottom_ring"],
                                   0.5 * (v["bottom_disc"] + v["bottom_ring"])))
        total = on_bottom * bottom + on_outer * v["wall"] + on_inner * v["inner_wall"]
        count = on_bottom.astype(float) + on_outer + on_inner
        return np.where(count > 0, total / np.maximum(count, 1), 0.0)

    fdim = section.mesh.topology.dim - 1
    facets = np.concatenate([section.facets(n) for n in velocities])
    dofs = dolfinx.fem.locate_dofs_topological(V, fdim, np.unique(facets))
    values = dolfinx.fem.Function(V)
    values.interpolate(value)
    on_boundary = np.zeros(len(values.x.array), dtype=bool)
    on_boundary[dofs] = True
    values.x.array[~on_boundary] = 0.0  # zero inside, so that a unit wall's values are its indicator
    return values, dofs


def wall_indicators(V, section: SectionMesh, scene: Scene) -> dict:
    """Wall name -> its indicator on V (1 on its dofs, 1/2 at its corners, 0 elsewhere): the test function of
    its reaction torque (``wall_values`` with that wall at unit velocity and the others at rest)."""
    velocities = walls(scene)
    return {name: wall_values(V, section, {k: float(k == name) for k in velocities}, scene.geometry)[0]
            for name in velocities}


def torque_scale(scene: Scene) -> float:
    """mu_s P_bottom R_s^3: the frictional torque scale of the disc, per radian (N m)."""
    m, g = scene.material, scene.geometry
    p_bottom = m.volume_fraction * m.grain_density * scene.drive.gravity * g.fill_height + scene.physics.surface_pressure
    return m.mu_s * p_bottom * g.disc_radius**3


def driving_wall(scene: Scene) -> str:
    """The wall whose torque is "the" torque: the disc of a split bottom, else the fastest wall."""
    velocities = walls(scene)
    if "bottom_disc" in velocities:
        return "bottom_disc"
    return max(velocities, key=lambda name: abs(velocities[name]))


def stress_torque_form(section: SectionMesh, scene: Scene, omega, viscosity):
    """int eta r^3 dOmega/dn dl over the driving wall (``driving_wall``), compiled: ``torque_record``'s stress
    measure (``viscosity`` a UFL expression)."""
    ds = ufl.Measure("ds", domain=section.mesh, subdomain_data=section.facet_tags,
                     metadata={"quadrature_degree": scene.quadrature_degree})
    stress = weakform.boundary_torque(omega, viscosity, ds(section.boundaries[driving_wall(scene)]))
    return dolfinx.fem.form(stress, jit_options=JIT_OPTIONS)


def torque_record(section: SectionMesh, scene: Scene, reactions: dict[str, float], omega, viscosity,
                  stress_form=None) -> dict:
    """The torques' record: every wall's reaction (N m, ``reactions``) in ``torques``, and for the driving wall
    (``driving_wall``) its reaction, the stress measure 2 pi int eta r^3 dOmega/dn dl (from the discrete
    gradient of ``omega``, ``viscosity`` a UFL expression; ``stress_form`` that form compiled already, by
    ``stress_torque_form``) and their difference in ``torque``."""
    comm = section.mesh.comm
    driver = driving_wall(scene)
    if stress_form is None:
        stress_form = stress_torque_form(section, scene, omega, viscosity)
    boundary = 2 * math.pi * comm.allreduce(dolfinx.fem.assemble_scalar(stress_form), op=MPI.SUM)
    value = reactions[driver]
    difference = abs(boundary - value)
    return {"torque": {"wall": driver, "reaction": value, "boundary": boundary,
                       # a rigid rotation has no torque at all: its reaction is exactly 0
                       "relative_difference": difference / abs(value) if value else difference,
                       "normalised": value / (2 * math.pi * torque_scale(scene))},  # T / (2 pi mu_s P_bottom R_s^3)
            "torques": reactions}
