"""The fits that turn samples into reported numbers: power laws with error bars, erf bands narrower than the
samples."""

import numpy as np
import pytest

from fem_couette.analysis.fits import power_law
from fem_couette.analysis.qoi import erf_profile, fit_band, resolved_band


def test_power_law_recovers_exponent_and_its_error_bar():
    """y = 2 x^0.6 with 2 % log-normal scatter, 200 draws: with the bars given, the fitted exponent lies within three
    standard errors of 0.6 in (nearly) every draw; from the scatter alone, the error bar is on average the
    textbook sigma / sqrt(sum (ln x - mean)^2)."""
    rng = np.random.default_rng(7)
    x = np.linspace(0.1, 0.6, 9)
    spread = 0.02 / np.sqrt(np.sum((np.log(x) - np.log(x).mean()) ** 2))
    misses, scatter_errors = 0, []
    for _ in range(200):
        y = 2 * x**0.6 * np.exp(rng.normal(0, 0.02, len(x)))
        with_errors = power_law(x, y, 0.02 * y)
        alone = power_law(x, y)
        misses += abs(with_errors.exponent - 0.6) > 3 * with_errors.exponent_error
        scatter_errors.append(alone.exponent_error)
        assert with_errors.exponent_error >= spread * (1 - 1e-12)  # never below what the given bars say
    assert misses <= 3  # 0.3 % expected beyond 3 sigma
    # from the scatter alone: an estimate with 7 degrees of freedom, right on average (to its 2 % sampling error)
    assert abs(np.mean(scatter_errors) / spread - 1) < 0.1
    exact = power_law(x, 2 * x**0.6)
    assert abs(exact.exponent - 0.6) < 1e-12 and exact.exponent_error < 1e-12 and abs(exact.prefactor - 2) < 1e-12


def test_power_law_needs_three_positive_points():
    with pytest.raises(ValueError, match="three or more positive"):
        power_law([1.0, 2.0], [1.0, 2.0])
    with pytest.raises(ValueError, match="three or more positive"):
        power_law([1.0, 2.0, 3.0], [1.0, -2.0, 3.0])


@pytest.mark.parametrize("width", [2e-3, 2e-4])
def test_a_band_narrower_than_the_samples_is_resolved(width):
    """An exact erf step of width 1/8 and 1/80 of the sample spacing: fit_band alone cannot measure it;
    resolved_band, sampling again around it, recovers centre and width to 1e-6 of the line."""
    x = np.linspace(0.0, 1.0, 65)
    centre = 0.3141

    def sample(xs):
        return erf_profile(xs, centre, width)

    alone = fit_band(x, sample(x), 1.0)
    assert abs(alone[1] - width) > 0.1 * width  # unresolved: the width is not measured
    found = resolved_band(x, sample(x), sample, 1.0)
    assert abs(found[0] - centre) < 1e-6 and abs(found[1] - width) < 1e-6 * max(1.0, width / 1e-6), found


@pytest.mark.parametrize("width", [2e-3, 2e-4, 0.05])
def test_the_fits_budget_changes_no_fit(monkeypatch, width):
    """fit_band's Levenberg-Marquardt budget (qoi.LM_EVALUATIONS, 200) against the former 2000: the same centre
    and width, bit for bit, for a resolved band (converged well within either) and for steps narrower than the
    samples (which run out of either, and are redone by the bounded fit from the same start)."""
    from fem_couette.analysis import qoi

    x = np.linspace(0.0, 1.0, 65)
    profile = erf_profile(x, 0.3141, width)
    shipped = fit_band(x, profile, 1.0)
    monkeypatch.setattr(qoi, "LM_EVALUATIONS", 2000)
    assert fit_band(x, profile, 1.0) == shipped
