"""Unit strings against hand-computed conversion factors."""

import math

import pytest

from noisefit.units import convert, param_unit, parse, rate_kind


@pytest.mark.parametrize(("value", "src", "dst", "expected"), [
    (0.15, "deg/sqrt(h)", "deg/s/sqrt(Hz)", 0.0025),  # issue 6's example: 0.15/60
    (1.0, "deg/h", "deg/s", 1 / 3600),
    (1.0, "deg/hr", "rad/s", math.pi / 180 / 3600),
    (1.0, "dps", "deg/s", 1.0),
    (1.0, "g", "m/s^2", 9.80665),
    (250.0, "ug/sqrt(Hz)", "m/s^2/sqrt(Hz)", 250 * 9.80665e-6),
    (1.0, "m/s/sqrt(h)", "m/s^2/sqrt(Hz)", 1 / 60),
    (1.0, "(deg/s)/sqrt(s)", "deg/h/sqrt(h)", 216000.0),
    (1.0, "deg/s^2", "deg/h^2", 3600.0**2),
    (1.0, "deg", "arcsec", 3600.0),
    (2.0, "mg", "ug", 2000.0),
    (1.0, "deg/√h", "deg/rt(h)", 1.0),
])
def test_convert(value, src, dst, expected):
    assert convert(value, src, dst) == pytest.approx(expected, rel=1e-12)


def test_param_units():
    assert convert(1.0, param_unit("N", "deg/s"), "deg/sqrt(h)") == pytest.approx(60.0)
    assert convert(1.0, param_unit("K", "rad/s"), "rad/h/sqrt(h)") == pytest.approx(216000.0)
    assert param_unit("B", "g") == "g"


def test_kinds_and_errors():
    assert rate_kind("rad/s") == "angular" and rate_kind("mg") == "linear"
    with pytest.raises(ValueError, match="different things"):
        convert(1.0, "deg/s", "m/s^2")
    with pytest.raises(ValueError, match="unknown unit"):
        parse("furlong/s")
    with pytest.raises(ValueError, match="not closed"):
        parse("deg/(s")
    with pytest.raises(TypeError):
        parse(3)
    with pytest.raises(ValueError, match="unknown parameter"):
        param_unit("X", "deg/s")


def test_param_units_of_terms_beyond_eq14():
    # the dotted parameters of the extra terms, in the data's rate units (the summary's
    # unit column); the eq. (14) names keep their suffixes
    assert param_unit("GaussMarkov.sigma", "deg/s") == "deg/s"
    assert param_unit("GaussMarkov.Tc", "deg/s") == "s"
    assert param_unit("Sinusoid.f0", "deg/s") == "Hz"
    assert param_unit("FlickerPM.h1", "1") == "(1)^2 s^2"
    assert param_unit("N", "deg/s") == "(deg/s)*sqrt(s)"
