"""The quick subset of the numerical-stability suite (benchmarks/hard_cases.py runs the whole one).

Every case starts from rest (Omega = 0 inside): the continuation, not the start, does the work.
"""

import pytest
from conftest import coarse_scene

from fem_couette.studies.cases import run_case

R_S = 0.09
CASES = {
    "shallow H/R_s = 0.1": {"geometry.fill_height": 0.1 * R_S},
    "deep H/R_s = 1.5": {"geometry.fill_height": 1.5 * R_S},
    "wall close R_o = 1.05 R_s": {"geometry.outer_radius": 1.05 * R_S, "geometry.fill_height": 0.5 * R_S},
    "quasi-static Omega_0 = 1e-3": {"drive.disc_angular_velocity": 1e-3, "geometry.fill_height": 0.5 * R_S},
    "inertial Omega_0 = 10, centripetal": {"drive.disc_angular_velocity": 10.0, "physics.centripetal_pressure": True,
                                           "geometry.fill_height": 0.5 * R_S},
    "papanastasiou": {"physics.regularisation": "papanastasiou", "geometry.fill_height": 0.5 * R_S},
}


@pytest.mark.parametrize("band_guide", ["expected", "computed"])
@pytest.mark.parametrize("label", CASES)
def test_hard_case_converges(label, band_guide):
    """Also on a mesh guided by a first solve 4x coarser still (64 d far away, 32 d along the band)."""
    changes = {**CASES[label], "mesh.band_guide": band_guide}
    row = run_case(coarse_scene(**changes), label, changes)
    assert row["converged"], row.get("diagnosis")
    assert row["final_reason"].startswith("CONVERGED")
    if label.startswith("shallow"):
        assert row["regime"] == "open"
    if label.startswith("deep"):
        assert row["regime"] == "closed"


def test_regularisation_to_1e9_is_converged():
    """Down to eps = 1e-9 Omega_0 (round-off in the rigid zones): the answer no longer depends on eps."""
    rows = [run_case(coarse_scene(**{"physics.regularisation_size": eps, "geometry.fill_height": 0.5 * R_S}))
            for eps in (1e-6, 1e-9)]
    assert all(r["converged"] for r in rows), [r.get("diagnosis") for r in rows]
    assert rows[1]["surface_centre"] == pytest.approx(rows[0]["surface_centre"], rel=1e-5)
    assert rows[1]["torque"] == pytest.approx(rows[0]["torque"], rel=1e-5)


def test_failure_is_a_row_with_its_diagnosis():
    row = run_case(coarse_scene(**{"solver.max_iterations": 1, "solver.max_cuts": 0}), "starved")
    assert not row["converged"]
    assert "continuation stage 1" in row["diagnosis"] and "DIVERGED_MAX_IT" in row["diagnosis"]
