"""Both tyre families: peak slip and peak mu of every curve, derivatives, combined slip."""

import math

import pytest

from tests.plant.tyre import MF_SURFACES, SURFACES, Burckhardt, MagicFormula, contact_forces, surface

# (slip at peak, peak mu), computed by hand from the coefficients:
#  MF with E = 1: phi = atan(B s) and the peak is at C atan(phi) = pi/2, so s = tan(tan(pi/(2C)))/B;
#  mf_dry (E = 0.97) and mf_gravel (E = 0) solved from B s - E (B s - atan B s) = tan(pi/(2C)).
MF_PEAKS = {
    "mf_wet": (math.tan(math.tan(math.pi / 4.6)) / 12.0, 0.82),
    "mf_snow": (math.tan(1.0) / 5.0, 0.30),
    "mf_ice": (math.tan(1.0) / 4.0, 0.10),
    "mf_gravel": (math.tan(math.pi / 3.0) / 4.3, 0.65),
}


def _mf_dry_peak_slip():
    target = math.tan(math.pi / 3.8)
    lo, hi = 0.0, 1.0
    for _ in range(100):
        s = 0.5 * (lo + hi)
        x = 10.0 * s
        if x - 0.97 * (x - math.atan(x)) < target:
            lo = s
        else:
            hi = s
    return s


@pytest.mark.parametrize("name", sorted(MF_PEAKS) + ["mf_dry"])
def test_mf_peaks(name):
    s_hand, mu_hand = MF_PEAKS.get(name, (_mf_dry_peak_slip(), 1.0))
    s, mu = surface(name).peak()
    assert s == pytest.approx(s_hand, abs=1e-6)
    assert mu == pytest.approx(mu_hand, rel=1e-9)


def test_the_issue_needs_a_peak_below_010_and_one_at_035_or_above():
    peaks = {n: surface(n).peak()[0] for n in MF_SURFACES}
    assert peaks["mf_wet"] < 0.10  # issue 8: wet surface peaking at ~0.09
    assert peaks["mf_gravel"] >= 0.35  # issue 8: loose gravel peaking at ~0.40
    assert 0.39 < peaks["mf_gravel"] < 0.41


@pytest.mark.parametrize("name", sorted(SURFACES) + sorted(MF_SURFACES))
def test_peak_is_the_maximum_and_derivative_matches(name):
    c = surface(name)
    s, mu = c.peak()
    grid = [i / 1000 for i in range(1001)]
    assert max(c.mu(x) for x in grid) <= mu + 1e-9
    for x in (0.01, 0.05, 0.2, 0.6, 0.95):
        h = 1e-6
        assert c.dmu(x) == pytest.approx((c.mu(x + h) - c.mu(x - h)) / (2 * h), rel=1e-4, abs=1e-6)
    assert c.mu(1.5) == c.mu(1.0) and c.dmu(1.5) == 0.0  # held beyond S_MAX


def test_scaling_keeps_the_peak_slip_in_both_families():
    for name in ("wet_asphalt", "mf_wet", "mf_gravel"):
        c = surface(name, 0.5)
        assert c.peak()[1] == pytest.approx(0.5, rel=1e-9)
        assert c.peak()[0] == pytest.approx(surface(name).peak()[0], abs=1e-6)
    assert isinstance(surface("mf_dry", 0.9), MagicFormula)
    assert isinstance(surface("snow", 0.1), Burckhardt)
    with pytest.raises(ValueError, match="unknown surface"):
        surface("mf_sand")


def test_mf_combined_slip_uses_the_same_friction_circle():
    c = surface("mf_dry")
    fx, fy, _, sx = contact_forces(c, 3000.0, 10.0, 0.0, 8.5, 0.3)  # straight: the curve
    assert fx == pytest.approx(-3000.0 * c.mu(0.15)) and fy == 0.0
    fx, fy, _, _ = contact_forces(c, 3000.0, 10.0, 5.0, 0.0, 0.3)  # locked, sliding sideways
    assert math.hypot(fx, fy) == pytest.approx(c.mu(1.0) * 3000.0)
    assert fx / fy == pytest.approx(10.0 / 5.0)
    alpha = 0.002  # cornering stiffness B C D per radian
    _, fy, _, _ = contact_forces(c, 3000.0, 20.0, 20.0 * math.tan(alpha), 20.0, 0.3)
    assert fy == pytest.approx(-10.0 * 1.9 * 1.0 * 3000.0 * math.tan(alpha), rel=0.02)
    for wr in (9.9, 9.0, 6.0, 1.0):  # the implicit step's stiffness
        _, _, d, _ = contact_forces(c, 3000.0, 10.0, 0.4, wr, 0.3)
        h = 1e-6
        fp = contact_forces(c, 3000.0, 10.0, 0.4, wr + h, 0.3)[0]
        fm = contact_forces(c, 3000.0, 10.0, 0.4, wr - h, 0.3)[0]
        assert d == pytest.approx((fp - fm) / (2 * h), rel=1e-4, abs=1e-3)
