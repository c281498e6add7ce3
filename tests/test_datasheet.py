"""Datasheet units, claims, check_datasheet, Kalibr imu.yaml and results.json.

Oracles: hand-computed unit factors (written out below), and simulated sensors with known
truth for the verdicts (tolerances from the estimator's standard error, see each test)."""

import json
import math

import numpy as np
import pytest

import noisefit as nf
from noisefit.datasheet import (
    Claim,
    check_datasheet,
    datasheet_factor,
    kalibr_yaml,
    parse_claim,
    results_dict,
    write_results_json,
)
from noisefit.params import BI_FACTOR, NoiseParams
from noisefit.results import Estimate


# ------------------------------------------------------------------ unit conversions by hand
def test_arw_to_noise_density_by_hand():
    # 0.15 deg/sqrt(h) = 0.15 deg / sqrt(3600 s) = 0.15/60 deg/s/sqrt(Hz) = 0.0025
    assert nf.units.convert(0.15, "deg/sqrt(h)", "deg/s/sqrt(Hz)") == pytest.approx(0.0025, rel=1e-14)
    assert NoiseParams.from_datasheet("deg/s", arw="0.15 deg/sqrt(h)").N == pytest.approx(0.0025, rel=1e-14)


@pytest.mark.parametrize("quantity, units, unit, expected", [
    ("arw", "deg/s", None, ("N", 60.0)),                           # sqrt(3600)
    ("noise_density", "deg/s", None, ("N", 1.0)),
    ("rrw", "deg/s", None, ("K", 3600 * 60.0)),                    # deg/h per sqrt(h): 3600 * sqrt(3600)
    ("bias_instability", "deg/s", None, ("B", 3600 * BI_FACTOR)),  # ADEV floor 0.664 B, in deg/h
    ("rate_ramp", "deg/s", None, ("R", 3600.0**2)),
    ("quantization", "deg/s", None, ("Q", 3600.0)),                # deg -> arcsec
    ("arw", "rad/s", None, ("N", 60 * 180 / math.pi)),
    ("arw", "deg/h", None, ("N", 60 / 3600)),                      # (deg/h) sqrt(s) = 1/3600 deg/sqrt(s)
    ("vrw", "m/s^2", None, ("N", 60.0)),                           # m/s/sqrt(h)
    ("vrw", "g", None, ("N", 9.80665 * 60)),
    ("noise_density", "m/s^2", None, ("N", 1 / 9.80665e-6)),       # ug/sqrt(Hz)
    ("noise_density", "mg", None, ("N", 1e3)),
    ("bias_instability", "g", "mg", ("B", 1e3 * BI_FACTOR)),
    ("arw", "deg/s", "deg/s/sqrt(Hz)", ("N", 1.0)),
])
def test_datasheet_factors_by_hand(quantity, units, unit, expected):
    name, factor = datasheet_factor(quantity, units, unit)
    assert name == expected[0]
    assert factor == pytest.approx(expected[1], rel=1e-12)


def test_bias_convention_coefficient():
    assert datasheet_factor("bias_instability", "deg/s", bias_convention="coefficient") == ("B", pytest.approx(3600.0))


# --------------------------------------------------------------------------------- claims
@pytest.mark.parametrize("claim, expected", [
    ("<= 0.15 deg/sqrt(h)", Claim("arw", "<=", 0.15, "deg/sqrt(h)")),
    ("<0.15deg/sqrt(h)", Claim("arw", "<", 0.15, "deg/sqrt(h)")),
    ("0.15", Claim("arw", "<=", 0.15, "deg/sqrt(h)")),
    (0.15, Claim("arw", "<=", 0.15, "deg/sqrt(h)")),
    ((">=", 0.15, "deg/s/sqrt(Hz)"), Claim("arw", ">=", 0.15, "deg/s/sqrt(Hz)")),
    ((0.15, "deg/sqrt(h)"), Claim("arw", "<=", 0.15, "deg/sqrt(h)")),
    (("≤", 1.5e-1), Claim("arw", "<=", 0.15, "deg/sqrt(h)")),
])
def test_parse_claim(claim, expected):
    assert parse_claim("arw", claim, "deg/s") == expected


@pytest.mark.parametrize("quantity, claim, units, match", [
    ("arw", "== 0.1 deg/sqrt(h)", "deg/s", "write e.g."),
    ("arw", "<= 0.1 deg/h", "deg/s", "does not fit"),
    ("arw", "<= 0.1", "m/s^2", "use vrw"),
    ("vrw", "<= 0.1", "deg/s", "use arw"),
    ("bogus", "<= 1", "deg/s", "unknown datasheet quantity"),
    ("arw", "<= -1", "deg/s", "must be finite and >= 0"),
])
def test_parse_claim_errors(quantity, claim, units, match):
    with pytest.raises(ValueError, match=match):
        parse_claim(quantity, claim, units)


# ------------------------------------------------------------------------ check_datasheet
# A white-plus-random-walk gyro: N = 0.005 deg/s/sqrt(Hz) (ARW 0.3 deg/sqrt(h)), K = 2e-4
# deg/s/sqrt(s) (RRW 43.2 deg/h/sqrt(h)), 1 h at 10 Hz. Cramer-Rao (design.md): relative sd of N
# about 1/sqrt(2n) = 0.4%, of K about 1.075 sqrt(tau_c/T) = 12% with tau_c = sqrt(3) N/K = 43 s.
# The claims below sit many of those sds (even 3x worse than the bound) from the truth, so the
# verdicts are not a matter of luck.
TRUTH = NoiseParams(N=0.005, K=2e-4)
DT = 0.1


@pytest.fixture(scope="module")
def sensor():
    y = nf.simulate(TRUTH, 36_000, DT, seed=11)
    return nf.allan_variance(y, DT, units="deg/s")


@pytest.fixture(scope="module")
def posterior(sensor):
    return nf.avar_posterior(sensor, components="NK", seed=3)


def test_check_datasheet_posterior_true_and_false_claim(posterior):
    table = check_datasheet(posterior, arw="<= 0.33 deg/sqrt(h)",          # true: 10% above truth
                            rrw=("<=", 20, "deg/h/sqrt(h)"),               # false: 46% of truth
                            noise_density="<= 0.0049 deg/s/sqrt(Hz)")     # false: 2% below truth (5 sd)
    assert list(table.index) == ["arw", "rrw", "noise_density"]
    assert table.loc["arw", "verdict"] == "consistent" and table.loc["arw", "p_holds"] > 0.99
    assert table.loc["rrw", "verdict"] == "inconsistent" and table.loc["rrw", "p_holds"] < 0.05
    assert table.loc["noise_density", "verdict"] == "inconsistent"
    # the estimate column is the posterior median in the claim's unit: ARW near 0.3 deg/sqrt(h)
    assert table.loc["arw", "estimate"] == pytest.approx(0.3, rel=0.03)
    assert table.loc["arw", "lo"] < table.loc["arw", "estimate"] < table.loc["arw", "hi"]
    # a component fixed at zero is flagged; a bound on it is trivially consistent
    bi = check_datasheet(posterior, bias_instability="<= 1 deg/h")
    assert bi.loc["bias_instability", "verdict"] == "consistent"
    assert "not in the model" in bi.loc["bias_instability", "note"]


def test_check_datasheet_undecided(posterior):
    # a bound at the posterior median: p about 0.5 -> undecided at level 0.95
    median_rrw = float(np.median(posterior.samples["K"])) * 216000
    table = check_datasheet(posterior, rrw=f"<= {median_rrw} deg/h/sqrt(h)")
    assert table.loc["rrw", "verdict"] == "undecided"
    assert 0.3 < table.loc["rrw", "p_holds"] < 0.7


def test_check_datasheet_classic(sensor):
    est = nf.lsq_fit(sensor, components="NK")
    table = check_datasheet(est, arw="<= 0.33", rrw="<= 20")
    assert table.loc["arw", "verdict"] == "consistent"
    assert table.loc["rrw", "verdict"] == "inconsistent"
    assert np.isnan(table.loc["arw", "p_holds"])
    lo, v, hi = table.loc["arw", ["lo", "estimate", "hi"]]
    assert lo <= v <= hi and v == pytest.approx(60 * est.params.N)


def test_check_datasheet_not_identified():
    slope = Estimate(params=NoiseParams(N=0.005, B=None), intervals={"N": (0.0049, 0.0051)},
                     method="slope", units="deg/s")  # a classic result with an unidentified term
    table = check_datasheet(slope, bias_instability="<= 5 deg/h", arw=">= 0.31")
    assert table.loc["bias_instability", "verdict"] == "not identified"
    assert table.loc["arw", "verdict"] == "inconsistent"  # interval [0.294, 0.306] < 0.31


def test_check_datasheet_needs_units_and_claims():
    no_units = Estimate(params=NoiseParams(N=1.0), intervals={}, method="x", units=None)
    with pytest.raises(ValueError, match="no units"):
        check_datasheet(no_units, arw="<= 1")
    with pytest.raises(ValueError, match="no claims"):
        check_datasheet(no_units, units="deg/s")


# ------------------------------------------------------------------------------- exports
def _yaml_values(text):
    out = {}
    for line in text.splitlines():
        if line.startswith("#") or ":" not in line:
            continue
        key, value = line.split("#")[0].split(":", 1)
        out[key.strip()] = value.strip()
    return out


class _Fake:
    def __init__(self, params, units, samples=None):
        self.params, self.units, self.method = params, units, "fake"
        self.intervals, self.upper_limits = {}, {}
        if samples is not None:
            self.samples = samples


def test_kalibr_yaml_by_hand():
    gyro = _Fake(NoiseParams(N=0.005, B=1e-3, K=2e-4), "deg/s")
    accel = _Fake(NoiseParams(N=1e-3, K=1e-5), "g")
    text = kalibr_yaml(gyro, accel, update_rate=100)
    v = _yaml_values(text)
    assert float(v["gyroscope_noise_density"]) == pytest.approx(0.005 * math.pi / 180, rel=1e-6)
    assert float(v["gyroscope_random_walk"]) == pytest.approx(2e-4 * math.pi / 180, rel=1e-6)
    assert float(v["accelerometer_noise_density"]) == pytest.approx(1e-3 * 9.80665, rel=1e-6)
    assert float(v["accelerometer_random_walk"]) == pytest.approx(1e-5 * 9.80665, rel=1e-6)
    assert v["update_rate"] == "100" and v["rostopic"] == "/imu0"
    assert "continuous-time" in text.lower() and "bias instability" in text


def test_kalibr_yaml_quantile_and_axes():
    rng = np.random.default_rng(0)
    draws = {n: np.zeros(4000) for n in "QNBKR"}
    draws["N"] = np.exp(rng.normal(np.log(0.005), 0.1, 4000))
    draws["K"] = np.exp(rng.normal(np.log(2e-4), 0.3, 4000))
    post = _Fake(NoiseParams(N=0.005, K=2e-4), "rad/s", draws)
    v50 = _yaml_values(kalibr_yaml(post))
    v95 = _yaml_values(kalibr_yaml(post, quantile=0.95))
    assert float(v50["gyroscope_noise_density"]) == pytest.approx(np.quantile(draws["N"], 0.5), rel=1e-6)
    assert float(v95["gyroscope_random_walk"]) == pytest.approx(np.quantile(draws["K"], 0.95), rel=1e-6)
    # one number per sensor: the largest over the axes
    other = _Fake(NoiseParams(N=0.01, K=1e-4), "rad/s")
    vmax = _yaml_values(kalibr_yaml([post, other]))
    assert float(vmax["gyroscope_noise_density"]) == pytest.approx(0.01, rel=1e-6)
    with pytest.raises(ValueError, match="angular units"):
        kalibr_yaml(_Fake(NoiseParams(N=1.0, K=1.0), "m/s^2"))


def test_results_json_round_trip(tmp_path, sensor):
    est = nf.lsq_fit(sensor, components="NK")
    path = write_results_json(tmp_path / "r.json", {"gyro": [est]}, truth=TRUTH, meta={"seed": 11})
    doc = json.loads(path.read_text())
    (ch,) = doc["channels"]
    assert ch["name"] == "gyro" and ch["truth"]["N"] == 0.005
    (r,) = ch["results"]
    assert r["params"]["N"] == pytest.approx(est.params.N)
    assert r["datasheet"]["arw"]["value"] == pytest.approx(60 * est.params.N)
    assert r["datasheet"]["arw"]["unit"] == "deg/sqrt(h)"
    assert r["param_units"]["K"] == "(deg/s)/sqrt(s)"
    assert results_dict(est)["intervals"]["N"] == pytest.approx(list(est.intervals["N"]))
