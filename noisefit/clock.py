"""Clocks and oscillators: the power-law h-coefficients, their map to Q, N, B, K, R, and the
modified Allan variance of the model.

The power-law model of fractional frequency (NIST SP 1065, W. J. Riley, "Handbook of
Frequency Stability Analysis", 2008, sec. 5.2 and Table 5 (the "AVAR / MVAR" coefficients);
IEEE Std 1139): the one-sided PSD of the fractional frequency y is

    S_y(f) = h2 f^2 + h1 f + h0 + h_1 / f + h_2 / f^2,    0 < f <= f_h,

(``h_1`` = h-1, ``h_2`` = h-2) plus a linear frequency drift ``y = D t``. The overlapping AVAR
of each term (SP 1065 Table 5, ``2 pi f_h tau >> 1`` for the PM terms):

===========  =====  =================================================  =======  ===============
noise        alpha  AVAR(tau)                                          IMU term  exact relation
===========  =====  =================================================  =======  ===============
white PM       2    ``3 f_h h2 / (4 pi^2 tau^2)``                        Q       ``Q^2 = f_h h2 / (4 pi^2)``
flicker PM     1    ``(1.038 + 3 ln(2 pi f_h tau)) h1 / (4 pi^2 tau^2)``  FlickerPM ``h1 = FlickerPM.h1``
white FM       0    ``h0 / (2 tau)``                                     N       ``N^2 = h0 / 2``
flicker FM    -1    ``2 ln2 h_1``                                        B       ``B^2 = pi h_1``
RW FM         -2    ``(2 pi^2 / 3) h_2 tau``                             K       ``K^2 = 2 pi^2 h_2``
drift          -    ``D^2 tau^2 / 2``                                    R       ``R = D``
===========  =====  =================================================  =======  ===============

so that each AVAR term equals the corresponding term of eq. (14),
``3 Q^2/tau^2 + N^2/tau + (2 ln2/pi) B^2 + K^2 tau/3 + R^2 tau^2/2``, for data in fractional
frequency (units "1": Q in s, N in s^1/2, B dimensionless, K in s^-1/2, R = D in s^-1;
h2 in s^3, h0 in s, h_1 dimensionless, h_2 in s^-1). The factors of 2 are the one-sided
S_y of SP 1065 against the two-sided rate PSD of IEEE Std 952 (white rate noise ``S = N^2``).
White PM is exactly Q for the sampled model: a white phase (time error) noise of standard
deviation ``sigma_x`` (s) at spacing tau0 has the one-sided ``S_x = 2 sigma_x^2 tau0`` up to
``f_h = 1/(2 tau0)``, so ``h2 = 4 pi^2 sigma_x^2 / f_h`` and ``Q = sigma_x``; the default
``f_h`` is that Nyquist frequency. Flicker PM has no term in eq. (14): it is the extra term
:class:`noisefit.theory.FlickerPM` ``(h1, f_h)``, whose parameter is h1 itself (s^2 for
fractional frequency; ``u^2 s^2`` for rate data in u), with the exact discrete-time AVAR
``h1 (4 Cin(a) - Cin(2a)) / (4 pi^2 tau^2)``, ``a = 2 pi f_h tau`` (the table's asymptote for
``a >> 1``; :mod:`noisefit.theory_flicker_pm`). A result without that term reports h1 as
not in its model (NaN).

MVAR (modified Allan variance, SP 1065 eq. (14)): `mvar` and `component_mvar` give the exact
expected MVAR of the sampled model (the same interval-mean rate samples as
:func:`noisefit.simulate` and :func:`noisefit.theory.avar` with ``dt``), by the structure
function: the inner sum of MVAR is ``S = sum_p w_p x_p`` with weights
``w = ones(m) * (1, -2, 1 at stride m)`` (length 3m + 1) on the phase, so
``E S^2 = sum_h G(h) r_w(h)`` with ``r_w`` the autocorrelation of w and G the generalised
covariance of the phase of each term (:mod:`noisefit.avar_lagcov`), and
``MVAR = E S^2 / (2 m^4)`` in rate-sum units (ramp: ``R^2 tau^2 / 2``, as AVAR; flicker PM
with its G of :func:`noisefit.theory_flicker_pm.flicker_pm_gcov`, ``extra=``). The
asymptotic SP 1065 values are ``MVAR / AVAR = 1/m`` (white PM, exactly), 0.5 (white FM),
0.674 (flicker FM), 0.825 (RW FM), 1 (drift).

HVAR (overlapping Hadamard variance, SP 1065 eq. (18)): `hvar` and `component_hvar`, the same
way with the third difference ``w = (-1, 3, -3, 1)`` at stride m, ``HVAR = E z^2 / (6 m^2)``
in rate-sum units; a linear frequency drift has no third difference, so its term is 0, and
white FM gives ``h0 / (2 tau)`` as AVAR does (SP 1065 Table 6).
"""

from __future__ import annotations

import math

import numpy as np

from noisefit.avar_lagcov import averaging_factors, gcov
from noisefit.params import NAMES, NoiseParams

__all__ = ["H_NAMES", "H_UNITS", "H_TABLE", "h_to_model", "h_to_params", "params_to_h",
           "h_frame", "mvar",
           "component_mvar", "mdev", "hvar", "component_hvar", "nyquist_fh", "posterior"]

#: The power-law coefficients, SP 1065 order (white PM .. RW FM), and the drift.
H_NAMES = ("h2", "h1", "h0", "h-1", "h-2", "D")
#: Units of each for fractional-frequency data (S_y in 1/Hz = s).
H_UNITS = {"h2": "s^3", "h1": "s^2", "h0": "s", "h-1": "1", "h-2": "s^-1", "D": "s^-1"}
#: h name -> (model parameter, factor c with ``param^2 = c h``; for h2 c = f_h/(4 pi^2)
#: is given by `h_to_params`, for D the relation is ``R = D``, for h1 the parameter is
#: ``FlickerPM.h1 = h1`` itself, the extra term :class:`noisefit.theory.FlickerPM`).
H_TABLE = {
    "h2": ("Q", None),
    "h1": ("FlickerPM.h1", None),
    "h0": ("N", 0.5),
    "h-1": ("B", math.pi),
    "h-2": ("K", 2.0 * math.pi**2),
    "D": ("R", None),
}


def nyquist_fh(tau0: float) -> float:
    """The measurement bandwidth ``f_h = 1 / (2 tau0)`` (Hz) of phase sampled at tau0 (s)."""
    tau0 = float(tau0)
    if not (math.isfinite(tau0) and tau0 > 0):
        raise ValueError(f"tau0 = {tau0!r} must be a positive number of seconds")
    return 0.5 / tau0


def _check_fh(f_h) -> float:
    f_h = float(f_h)
    if not (math.isfinite(f_h) and f_h > 0):
        raise ValueError(f"f_h = {f_h!r} must be a positive bandwidth in Hz (1/(2 tau0) for "
                         "sampled phase)")
    return f_h


def h_to_params(h, *, f_h: float) -> NoiseParams:
    """NoiseParams (fractional-frequency units) of power-law coefficients ``h`` (a mapping of
    `H_NAMES` to values; missing names count as 0) with measurement bandwidth ``f_h`` (Hz).
    Raises ValueError for a nonzero h1 (flicker PM has no term in eq. (14): use `h_to_model`).

    ``Q = sqrt(f_h h2) / (2 pi)``, ``N = sqrt(h0 / 2)``, ``B = sqrt(pi h-1)``,
    ``K = pi sqrt(2 h-2)``, ``R = D`` (module docstring).
    """
    f_h = _check_fh(f_h)
    bad = [k for k in h if k not in H_NAMES]
    if bad:
        raise ValueError(f"unknown coefficient(s) {bad}; use {H_NAMES}")
    v = {k: float(h.get(k, 0.0) or 0.0) for k in H_NAMES}
    for k, x in v.items():
        if not math.isfinite(x) or (x < 0 and k != "D"):
            raise ValueError(f"{k} = {x!r} must be finite and >= 0")
    if v["h1"] != 0.0:
        raise ValueError("h1 (flicker PM) has no term in eq. (14); it cannot be mapped to Q N B K "
                         "R: use h_to_model(h, f_h=...), which gives it as theory.FlickerPM")
    return NoiseParams(Q=math.sqrt(f_h * v["h2"]) / (2 * math.pi), N=math.sqrt(0.5 * v["h0"]),
                       B=math.sqrt(math.pi * v["h-1"]), K=math.sqrt(2 * math.pi**2 * v["h-2"]),
                       R=abs(v["D"]))


def h_to_model(h, *, f_h: float) -> tuple:
    """(NoiseParams, extra) of power-law coefficients `h` (as `h_to_params`), with a nonzero
    h1 as the extra term ``(theory.FlickerPM(h1, f_h),)`` (else ``()``): what
    :func:`noisefit.theory.avar`, :func:`mvar` and :func:`noisefit.simulate` take."""
    from noisefit.theory_extra import FlickerPM

    h = dict(h)
    h1 = float(h.pop("h1", 0.0) or 0.0)
    if not (math.isfinite(h1) and h1 >= 0):
        raise ValueError(f"h1 = {h1!r} must be finite and >= 0")
    params = h_to_params(h, f_h=f_h)
    return params, ((FlickerPM(h1, f_h=_check_fh(f_h)),) if h1 > 0 else ())


def params_to_h(params, *, f_h: float, extra=()) -> dict:
    """The h-coefficients (dict over `H_NAMES`) of NoiseParams in fractional-frequency units,
    bandwidth ``f_h`` (Hz); ``h1`` from a FlickerPM term in `extra` (or a ``"FlickerPM.h1"``
    or ``"h1"`` key of a mapping `params`), else 0. Arrays (posterior draws) map
    elementwise. The inverse of `h_to_params` / `h_to_model` (``D = R >= 0``: the sign of a
    drift is not in the AVAR)."""
    f_h = _check_fh(f_h)
    h1 = _h1_of(params, extra)
    p = params.filled() if hasattr(params, "filled") else params
    get = (lambda n: np.asarray(getattr(p, n), dtype=float)) if hasattr(p, "Q") else \
        (lambda n: np.asarray(p.get(n, 0.0), dtype=float))
    Q, N, B, K, R = (get(n) for n in NAMES)
    out = {"h2": 4 * math.pi**2 * Q**2 / f_h, "h1": h1 + np.zeros_like(Q), "h0": 2 * N**2,
           "h-1": B**2 / math.pi, "h-2": K**2 / (2 * math.pi**2), "D": np.abs(R)}
    return {k: (float(v) if np.ndim(v) == 0 else v) for k, v in out.items()}


def _h1_of(params, extra) -> np.ndarray:
    """h1 of a model: the FlickerPM term of `extra`, or a mapping's "FlickerPM.h1" / "h1"."""
    from noisefit.theory_extra import check_extra

    terms = [t for t in check_extra(extra) if t.KIND == "FlickerPM"]
    if terms:
        return np.asarray(terms[0].h1, dtype=float)
    if isinstance(params, dict):
        return np.asarray(params.get("FlickerPM.h1", params.get("h1", 0.0)), dtype=float)
    return np.asarray(0.0)


def h_frame(result, *, f_h: float | None = None, level: float | None = None):
    """A result's parameters as power-law coefficients: a DataFrame indexed by `H_NAMES` with
    value, lo, hi (the result's own interval: posterior quantiles mapped draw by draw, which
    are the mapped quantiles since each map is monotone), upper_limit, unit, imu_parameter.

    ``f_h`` (Hz) defaults to ``1 / (2 dt)`` of the result's curve (``result.av.dt``), else
    1/(2 s). h1 is the result's ``FlickerPM.h1`` (posterior median and interval), or NaN
    with "not in model" where its model has no FlickerPM term.
    """
    import pandas as pd

    if f_h is None:
        av = getattr(result, "av", None)
        dt = getattr(av, "dt", None)
        f_h = nyquist_fh(dt) if dt else 0.5
    f_h = _check_fh(f_h)
    params = result.params
    intervals = dict(result.intervals or {})
    upper = dict(result.upper_limits or {})
    rows = []
    for h in H_NAMES:
        name = H_TABLE[h][0]
        if h == "h1":
            rows.append(_h1_row(result, name, intervals, upper))
            continue

        def conv(x, name=name, h=h):
            if x is None:
                return math.nan
            return float(params_to_h({name: float(x)}, f_h=f_h)[h])

        iv = intervals.get(name)
        lo, hi = (math.nan, math.nan) if iv is None else (conv(iv[0]), conv(iv[1]))
        rows.append({"coefficient": h, "value": conv(getattr(params, name)), "lo": lo, "hi": hi,
                     "upper_limit": bool(upper.get(name, False)), "unit": H_UNITS[h],
                     "imu_parameter": name})
    return pd.DataFrame(rows).set_index("coefficient")


def _h1_row(result, name: str, intervals: dict, upper: dict) -> dict:
    """h_frame's h1 row: the result's FlickerPM.h1 (median of its draws, else its fitted
    term), or NaN "not in model"."""
    samples = getattr(result, "samples", None) or {}
    value = math.nan
    if name in samples:
        value = float(np.median(np.asarray(samples[name], dtype=float)))
    else:
        for t in getattr(getattr(result, "fit", None), "terms", ()) or ():
            if isinstance(t, dict) and t.get("term") == "FlickerPM":
                value = float(t["h1"])
    iv = intervals.get(name)
    lo, hi = (math.nan, math.nan) if iv is None else (float(iv[0]), float(iv[1]))
    return {"coefficient": "h1", "value": value, "lo": lo, "hi": hi,
            "upper_limit": bool(upper.get(name, False)), "unit": H_UNITS["h1"],
            "imu_parameter": name if math.isfinite(value) else "not in model"}


# ------------------------------------------------------------------------------------------
# MVAR of the model, exact for the sampled processes
# ------------------------------------------------------------------------------------------

def _weights_autocorr(m: int) -> np.ndarray:
    """Autocorrelation r(h), h = 0..3m-1, of the MVAR weights (integers, exact): w is
    ones(m) convolved with (1 at 0, -2 at m, 1 at 2m), 3m weights on x[k .. k + 3m - 1]."""
    second = np.zeros(2 * m + 1)
    second[[0, m, 2 * m]] = (1.0, -2.0, 1.0)
    w = np.convolve(np.ones(m), second)
    L = 1 << int(math.ceil(math.log2(2 * w.size)))
    f = np.fft.rfft(w, L)
    r = np.fft.irfft(f * np.conj(f), L)[: w.size]
    return np.rint(r)


def _unit_mvar(m: int, dt: float) -> np.ndarray:
    """MVAR per unit squared parameter (NAMES order) at tau = m dt, u^2."""
    r = _weights_autocorr(m)
    h = np.arange(r.size, dtype=float)
    mult = np.where(h == 0, 1.0, 2.0) * r          # sum over +-h
    norm = 2.0 * float(m) ** 4
    out = np.zeros(5)
    out[NAMES.index("Q")] = r[0] / dt**2 / norm
    for c in ("N", "K"):
        g = gcov(c, h.astype(np.longdouble), dt)
        out[NAMES.index(c)] = float(np.sum(mult.astype(np.longdouble) * g)) / norm
    out[NAMES.index("B")] = float(np.sum(mult * gcov("B", h, dt))) / norm
    out[NAMES.index("R")] = (m * dt) ** 2 / 2.0
    return out


def _component_curves(unit, params, tau, dt) -> dict:
    """dict NAMES -> (n_tau,) array: ``param^2 * unit(m, dt)[name]`` at ``tau = m dt`` (s),
    for `params` a NoiseParams or a mapping of NAMES; `unit(m, dt)` gives the (5,) curve per
    unit squared parameter (u^2) at one averaging factor m."""
    tau = np.atleast_1d(np.asarray(tau, dtype=float))
    dt = float(dt)
    m = averaging_factors(tau, dt, rtol=1e-9)
    p = params.filled() if hasattr(params, "filled") else NoiseParams(**params).filled()
    U = np.stack([unit(int(mi), dt) for mi in m])   # (n_tau, 5)
    return {n: float(getattr(p, n)) ** 2 * U[:, i] for i, n in enumerate(NAMES)}


def _mvar_weights(m: int) -> tuple[np.ndarray, np.ndarray, float]:
    """(lags h, weights c, norm) with ``MVAR = sum_h c_h G(h) / norm`` for a generalised
    covariance G of the phase (rate-sum units) at tau = m dt."""
    r = _weights_autocorr(m)
    h = np.arange(r.size, dtype=float)
    return h, np.where(h == 0, 1.0, 2.0) * r, 2.0 * float(m) ** 4


def _hvar_weights(m: int) -> tuple[np.ndarray, np.ndarray, float]:
    """(lags, weights, norm) of HVAR as `_mvar_weights` (third differences at stride m)."""
    lags = np.array([0, m, 2 * m, 3 * m], dtype=float)
    coef = np.array([-1.0, 3.0, -3.0, 1.0])
    return (lags[:, None] - lags[None, :]).ravel(), np.outer(coef, coef).ravel(), \
        6.0 * float(m) ** 2


def _extra_curves(weights, extra, tau, dt) -> dict:
    """The FlickerPM terms of `extra` as curves (key "FlickerPM"): ``h1 sum_h c_h G(h) /
    norm`` with :func:`noisefit.theory_flicker_pm.flicker_pm_gcov`, u^2. Other kinds are a
    ValueError (their MVAR/HVAR is not derived here)."""
    from noisefit.theory_extra import check_extra
    from noisefit.theory_flicker_pm import flicker_pm_gcov, resolve_fh

    terms = check_extra(extra)
    bad = [t.KIND for t in terms if t.KIND != "FlickerPM"]
    if bad:
        raise ValueError(f"extra holds {bad}: the clock MVAR/HVAR take FlickerPM terms only")
    if len(terms) > 1:
        raise ValueError("extra holds more than one FlickerPM term; give one")
    if not terms:
        return {}
    t = terms[0]
    tau = np.atleast_1d(np.asarray(tau, dtype=float))
    f_h = resolve_fh(t.f_h, float(dt))
    unit = []
    for mi in averaging_factors(tau, float(dt), rtol=1e-9):
        h, c, norm = weights(int(mi))
        unit.append(float(np.sum(c * flicker_pm_gcov(h, f_h, float(dt)))) / norm)
    return {"FlickerPM": float(t.h1) * np.array(unit)}


def component_mvar(params, tau, *, dt: float, extra=()) -> dict:
    """Each term of `mvar`: dict NAMES -> (n_tau,) array, u^2 (fractional frequency squared
    for clock data), and "FlickerPM" for a :class:`noisefit.theory.FlickerPM` term in
    `extra` (the only extra term taken here)."""
    out = _component_curves(_unit_mvar, params, tau, dt)
    out.update(_extra_curves(_mvar_weights, extra, tau, dt))
    return out


def mvar(params, tau, *, dt: float, extra=()) -> np.ndarray:
    """Exact expected modified Allan variance (SP 1065 eq. (14)) of the five-term model
    sampled at ``dt`` (s), at ``tau`` = m dt (s), u^2, plus flicker PM (h1) where `extra`
    holds a FlickerPM term. NumPy (not traced). For clock data in fractional frequency,
    params and extra from `h_to_model`."""
    return sum(component_mvar(params, tau, dt=dt, extra=extra).values())


def mdev(params, tau, *, dt: float, extra=()) -> np.ndarray:
    """``sqrt(mvar)``, u."""
    return np.sqrt(mvar(params, tau, dt=dt, extra=extra))


def _unit_hvar(m: int, dt: float) -> np.ndarray:
    """HVAR per unit squared parameter (NAMES order) at tau = m dt, u^2."""
    w = np.zeros(3 * m + 1)
    w[[0, m, 2 * m, 3 * m]] = (-1.0, 3.0, -3.0, 1.0)
    lags = np.array([0, m, 2 * m, 3 * m], dtype=float)
    coef = np.array([-1.0, 3.0, -3.0, 1.0])
    h = lags[:, None] - lags[None, :]
    cc = coef[:, None] * coef[None, :]
    norm = 6.0 * float(m) ** 2
    out = np.zeros(5)
    out[NAMES.index("Q")] = float(np.sum(coef**2)) / dt**2 / norm
    for c in ("N", "K"):
        g = gcov(c, h.astype(np.longdouble), dt)
        out[NAMES.index(c)] = float(np.sum(cc.astype(np.longdouble) * g)) / norm
    out[NAMES.index("B")] = float(np.sum(cc * gcov("B", h, dt))) / norm
    return out  # R: 0


def component_hvar(params, tau, *, dt: float, extra=()) -> dict:
    """Each term of `hvar`: dict NAMES -> (n_tau,) array, u^2 (R's is 0), and "FlickerPM"
    for a FlickerPM term in `extra`."""
    out = _component_curves(_unit_hvar, params, tau, dt)
    out.update(_extra_curves(_hvar_weights, extra, tau, dt))
    return out


def hvar(params, tau, *, dt: float, extra=()) -> np.ndarray:
    """Exact expected overlapping Hadamard variance (SP 1065 eq. (18)) of the five-term model
    sampled at ``dt`` (s), at ``tau`` = m dt (s), u^2 (the drift R drops out), plus flicker PM
    where `extra` holds a FlickerPM term. NumPy."""
    return sum(component_hvar(params, tau, dt=dt, extra=extra).values())


# ------------------------------------------------------------------------------------------
# The posterior of a clock from its phase
# ------------------------------------------------------------------------------------------

def posterior(data, tau0: float, *, deviations=("adev", "mdev"), components="QN",
              flicker_pm: bool = True, taus="octave", units: str | None = None,
              data_type: str = "phase", **kwargs):
    """Posterior of a clock's noise from its record `data` at spacing `tau0` (s): phase
    (time error, ``data_type="phase"``; s, or `units`) or fractional frequency
    (``data_type="freq"``; "1", or `units`), from its overlapping ADEV curve alone
    (``deviations=("adev",)``: :func:`noisefit.avar_posterior` with ``extra=("FlickerPM",)``)
    or jointly with MDEV and/or HDEV, cross-covariances included (``("adev", "mdev")``, the
    default, ``("adev", "hdev")``, ``("adev", "mdev", "hdev")``:
    :func:`noisefit.joint_posterior.adev_mdev_posterior`, with its predictive check over every
    curve and its upper limits), every curve at `taus` (octave: m = 1, 2, 4, .. up to N/4)
    and under the same prior. `components`: letters of "QNBKR" (white PM = Q, white FM = N,
    flicker FM = B, RW FM = K, drift = R); `flicker_pm`: add h1 (f_h = 1/(2 tau0)). Further
    keywords (walkers, steps, seed, prior, level, progress, ...) go to the posterior.
    :func:`h_frame` gives the result as h-coefficients."""
    from noisefit.avar import allan_variance
    from noisefit.deviations import deviation

    kinds = (deviations,) if isinstance(deviations, str) else tuple(deviations)
    if kinds not in (("adev",), ("adev", "mdev"), ("adev", "hdev"), ("adev", "mdev", "hdev")):
        raise ValueError(f"deviations = {deviations!r}: use ('adev',), ('adev', 'mdev'), "
                         "('adev', 'hdev') or ('adev', 'mdev', 'hdev')")
    if data_type not in ("phase", "freq"):
        raise ValueError(f"data_type = {data_type!r}: a clock record is 'phase' (time error) "
                         "or 'freq' (fractional frequency)")
    av = allan_variance(data, tau0, taus=taus, data_type=data_type, units=units)
    if kinds == ("adev",):
        from noisefit.avar_path import avar_posterior

        return avar_posterior(av, components=components,
                              extra=("FlickerPM",) if flicker_pm else (), **kwargs)
    from noisefit.joint_posterior import adev_mdev_posterior

    short = np.asarray(av.tau)[np.asarray(av.m) <= (int(av.n_samples) + 1) // 3 - 1]
    curves = {k: deviation(data, tau0, kind=k, data_type=data_type, units=units, alpha=0,
                           taus=short) for k in kinds[1:]}
    return adev_mdev_posterior(av, curves.get("mdev"), hd=curves.get("hdev"),
                               components=components, flicker_pm=flicker_pm, **kwargs)
