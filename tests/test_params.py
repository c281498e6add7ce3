"""NoiseParams, component parsing and datasheet conversions against hand-computed values."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import noisefit as nf
from noisefit.params import BI_FACTOR, parse_components


def test_bi_factor_is_the_flicker_adev_floor():
    # closed form: ADEV floor of flicker = sqrt(2 ln2 / pi) B (IEEE 952 Annex C)
    assert BI_FACTOR == pytest.approx(0.664282, abs=1e-6)


def test_datasheet_gyro_deg_per_s_hand_values():
    p = nf.NoiseParams(Q=1e-4, N=0.0025, B=1e-3, K=1e-5, R=1e-7)
    ds = p.to_datasheet("deg/s")
    assert ds["arw"] == (pytest.approx(0.15), "deg/sqrt(h)")  # 60 * N
    assert ds["noise_density"][0] == pytest.approx(0.0025)
    assert ds["quantization"][0] == pytest.approx(0.36)  # 3600 arcsec/deg
    assert ds["bias_instability"][0] == pytest.approx(3.6 * 0.6642824702)  # 3600 * 0.664 B
    assert ds["rrw"][0] == pytest.approx(2.16)  # 216000 * K
    assert ds["rate_ramp"][0] == pytest.approx(1.296)  # 3600^2 * R
    coef = p.to_datasheet("deg/s", bias_convention="coefficient")
    assert coef["bias_instability"][0] == pytest.approx(3.6)


def test_datasheet_rad_per_s_and_accel():
    p = nf.NoiseParams(N=1e-4)
    assert p.to_datasheet("rad/s")["arw"][0] == pytest.approx(1e-4 * 180 / math.pi * 60)
    a = nf.NoiseParams(N=1e-3, B=1e-4)
    ds = a.to_datasheet("m/s^2")
    assert ds["vrw"][0] == pytest.approx(0.06)  # 60 * N m/s/sqrt(h)
    assert ds["noise_density"][0] == pytest.approx(1e-3 / 9.80665e-6)  # ug/sqrt(Hz)
    assert ds["bias_instability"][0] == pytest.approx(1e-4 * BI_FACTOR / 9.80665e-6)
    g = nf.NoiseParams(N=1e-4).to_datasheet("g")
    assert g["vrw"][0] == pytest.approx(1e-4 * 9.80665 * 60)
    assert "arw" not in ds and "vrw" not in p.to_datasheet("deg/s")


def test_from_datasheet_round_trip_and_forms():
    p = nf.NoiseParams.from_datasheet("deg/s", arw=0.15, bias_instability="8 deg/h",
                                      rrw=(3.0, "deg/h/sqrt(h)"), quantization=0.5)
    assert p.N == pytest.approx(0.0025)
    assert p.B == pytest.approx(8 / 3600 / BI_FACTOR)
    assert p.K == pytest.approx(3 / 216000)
    assert p.Q == pytest.approx(0.5 / 3600)
    back = p.to_datasheet("deg/s")
    assert back["bias_instability"][0] == pytest.approx(8.0)
    q = nf.NoiseParams.from_datasheet("deg/s", bias_instability=8, bias_convention="coefficient")
    assert q.B == pytest.approx(8 / 3600)
    a = nf.NoiseParams.from_datasheet("m/s^2", vrw=0.06, noise_density=(1e-3 / 9.80665e-6, "ug/sqrt(Hz)"))
    assert a.N == pytest.approx(1e-3)


def test_pytree_grad_and_vmap():
    p = nf.NoiseParams(Q=0.0, N=2.0, B=0.0, K=3.0, R=0.0)
    g = jax.grad(lambda q: q.N**2 + q.K**3)(p)
    assert isinstance(g, nf.NoiseParams)
    assert float(g.N) == pytest.approx(4.0) and float(g.K) == pytest.approx(27.0)
    batch = nf.NoiseParams(*(jnp.arange(3.0) for _ in range(5)))
    out = jax.vmap(lambda q: q.N + q.R)(batch)
    np.testing.assert_allclose(out, 2 * np.arange(3.0))
    assert jax.tree_util.tree_leaves(p) == [0.0, 2.0, 0.0, 3.0, 0.0]


def test_frozen_filled_and_replace():
    p = nf.NoiseParams(N=1.0, B=None)
    with pytest.raises(AttributeError):
        p.N = 2.0
    assert p.filled().B == 0.0 and p.replace(N=3.0).N == 3.0
    assert p.as_dict() == {"Q": 0.0, "N": 1.0, "B": None, "K": 0.0, "R": 0.0}


@pytest.mark.parametrize(("kwargs", "exc", "match"), [
    ({"N": -1.0}, ValueError, "negative"),
    ({"K": float("nan")}, ValueError, "not finite"),
    ({"B": "big"}, TypeError, "number"),
])
def test_bad_params(kwargs, exc, match):
    with pytest.raises(exc, match=match):
        nf.NoiseParams(**kwargs)


def test_bad_datasheet_input():
    with pytest.raises(ValueError, match="bias_convention"):
        nf.NoiseParams(B=1.0).to_datasheet("deg/s", bias_convention="floor")
    with pytest.raises(ValueError, match="unknown datasheet quantity"):
        nf.NoiseParams.from_datasheet("deg/s", arv=0.1)
    with pytest.raises(ValueError, match="different"):
        nf.NoiseParams.from_datasheet("deg/s", arw=(0.1, "deg/h"))
    with pytest.raises(ValueError, match="not a rate unit"):
        nf.NoiseParams(N=1.0).to_datasheet("deg")


def test_parse_components():
    assert parse_components("RKN") == ("N", "K", "R")
    assert parse_components(["B", "Q"]) == ("Q", "B")
    with pytest.raises(ValueError, match="unknown component"):
        parse_components("NX")
    with pytest.raises(ValueError, match="empty"):
        parse_components("")


def test_jit_lowering_accepts_noise_params():
    # jax rebuilds the pytree with placeholder leaves while lowering; validation must let them pass
    f = jax.jit(lambda q: q.N**2 + q.K)
    p = nf.NoiseParams(N=1.0, K=2.0)
    assert float(f.lower(p).compile()(p)) == 3.0
