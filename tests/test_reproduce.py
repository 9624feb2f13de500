"""The paper reproduction: its analysis of sweep rows (exact cases) and the --quick run end to end."""

import json
import math

import numpy as np
import pytest

from fem_couette.studies import reproduce
from fem_couette.studies.reproduce import Plan, crossing, hysteresis, power_law, transition


def rows_of(h, wp):
    return [{"height_ratio": a, "precession": b, "converged": True} for a, b in zip(h, wp)]


def test_transition_points_of_a_piecewise_linear_precession():
    """omega_p linear between samples: the interpolated crossings are exact."""
    h = np.array([0.60, 0.68, 0.70, 0.72, 0.74, 0.80])
    wp = np.array([0.0, 0.01, 0.25, 0.75, 0.99, 1.0])
    t = transition(rows_of(h, wp))
    assert t["start"] == pytest.approx(0.68 + (0.03 - 0.01) / 0.24 * 0.02, abs=1e-14)
    assert t["centre"] == pytest.approx(0.71, abs=1e-14)
    assert t["end"] == pytest.approx(0.72 + (0.97 - 0.75) / 0.24 * 0.02, abs=1e-14)
    assert t["width"] == pytest.approx(t["end"] - t["start"])
    assert t["largest_decrease"] == 0 and t["largest_step"] == pytest.approx(0.5)
    shuffled = rows_of(h[::-1], wp[::-1])  # the order of the rows does not matter
    assert transition(shuffled)["centre"] == pytest.approx(0.71, abs=1e-14)


def test_transition_reports_a_decrease_and_a_missing_crossing():
    t = transition(rows_of([0.6, 0.7, 0.8], [0.0, 0.2, 0.1]))
    assert t["largest_decrease"] == pytest.approx(0.1) and t["centre"] is None and t["width"] is None
    assert crossing(np.array([0.0, 1.0]), np.array([0.2, 0.4]), 0.5) is None


def test_hysteresis_is_the_largest_difference_on_common_heights():
    up = rows_of([0.6, 0.7, 0.8], [0.0, 0.3, 1.0])
    down = rows_of([0.8, 0.7, 0.65], [1.0, 0.36, 0.1])
    assert hysteresis(up, down) == pytest.approx(0.06)
    assert hysteresis(up, up) == 0.0


@pytest.mark.parametrize("alpha", [0.38, 0.5, 1.0])
def test_power_law_recovers_an_exact_exponent(alpha):
    x = np.geomspace(1e-4, 3e-2, 7)
    fit = power_law(x, 2.5 * x**alpha)
    assert fit["exponent"] == pytest.approx(alpha, abs=1e-12)
    assert fit["prefactor"] == pytest.approx(2.5, rel=1e-10)
    assert fit["fit_error"] < 1e-10
    noisy = power_law(x, 2.5 * x**alpha * (1 + 0.05 * np.sin(np.arange(7))))
    assert 1e-4 < noisy["fit_error"] < 0.1


def test_scaled_scene_doubles_lengths_and_multiplies_the_rate_by_sqrt2():
    base = reproduce.base_scene(Plan.full())
    big = reproduce.scaled(base, 2.0, 0.16, False)
    assert big.geometry.disc_radius == pytest.approx(2 * base.geometry.disc_radius)
    assert big.geometry.fill_height == pytest.approx(big.geometry.disc_radius / 2)
    assert big.drive.disc_angular_velocity == pytest.approx(0.16 * math.sqrt(2))
    assert big.mesh.band_size == pytest.approx(2 * base.mesh.band_size)
    assert big.material.grain_diameter == base.material.grain_diameter
    assert not big.physics.centripetal_pressure and base.physics.centripetal_pressure


def test_reproduce_quick(tmp_path):
    """The CI variant: qualitative results of the paper on a coarse P1 mesh."""
    out = tmp_path / "paper"
    results = reproduce.run(out, quick=True, processes=2)
    data = json.loads((out / "reproduction.json").read_text())
    sweeps = data["sweeps"]
    up = sorted(sweeps["H_up_0.16_L0"], key=lambda r: r["height_ratio"])
    by_height = {round(r["height_ratio"], 3): r for r in up}
    assert by_height[0.5]["regime"] == "open" and by_height[0.84]["regime"] == "closed"
    wp = [r["precession"] for r in up]
    assert all(b >= a - 1e-6 for a, b in zip(wp, wp[1:]))  # rising monotonically through the transition
    assert wp[0] < 0.03 < 0.97 < wp[-1]
    for ratio, key in ((0.5, "surface_width"), (0.84, "axis_width")):
        rows = sorted(sweeps[f"rate_{ratio:g}_L0"], key=lambda r: r["values"]["drive.disc_angular_velocity"])
        widths = [r[key] for r in rows]
        assert all(b > a for a, b in zip(widths, widths[1:]))  # widths grow with Omega_0
        assert results["exponent"][f"{ratio:g}"]["exponent"] > 0
    assert results["hysteresis"]["0.16"] < 1e-3
    assert results["broadening"]["mean"]["value"] > 1.5  # bands broader at 3.2 rad/s than at 0.16
    assert results["width_trend"]["monotone"] == {"L0": True}  # open surface width grows with H
    depth = results["exponent_depth"]  # the exponent is also measured below the surface
    assert sorted(depth) == ["0.5", "0.75", "0.9"] and all(e["exponent"] > 0 for e in depth.values())
    report = (out / "REPORT.md").read_text()
    assert "Transition height" in report and "Width exponent" in report
    for name in ("fig2abc_omega_maps", "fig2d_band_positions", "fig3_precession", "fig4_widths",
                 "fig5_widths_rate", "coulomb_limit"):
        assert (out / "figures" / f"{name}.png").exists() and (out / "figures" / f"{name}.pdf").exists()
