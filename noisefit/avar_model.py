"""The AVAR likelihood of a model beyond eq. (14), and the choice of its terms ("auto").

A model is eq. (14)'s sampled components (letters of "QNBKR") plus extra terms of
:mod:`noisefit.theory` (design.md, "Real sensors are not eq. (14)"):

* ``GaussMarkov(sigma, Tc)`` (IEEE 952 C.1.7), parameters ``GaussMarkov.sigma`` [u] and
  ``GaussMarkov.Tc`` [s];
* ``Sinusoid(A, f0)`` (IEEE 952 C.1.6, random phase), ``Sinusoid.A`` [u], ``Sinusoid.f0`` [Hz];
* the sensor's filter on the white (N) part: ``LowPass(a)``, parameter ``LowPass.a`` (1), or
  ``MovingAverage(L)`` with L given (an integer, not sampled).

Every parameter is sampled as its log10 (the same transform as the five, priors below) and
named in results by these dotted names (``Posterior.names``, ``samples``, ``summary``,
``to_frame``, results.json).

Mean. The exact expected AVAR of every term at ``tau = m dt`` (:func:`noisefit.theory.avar`
with ``dt`` and ``extra``), differentiable in every parameter.

Covariance, Gaussian terms. Each Gaussian component c (Q, N filtered or not, B, K, each
GaussMarkov) enters the covariance of the AVAR estimates through its generalised covariance
``G_c`` of the cumulative sum (avar_likelihood's module docstring), so the exact
``Cov(avar_i, avar_j) = 2 tr(A_i S A_j S)`` is again ``sum_{c,d} w_ci w_dj T[i, j, c, d]`` with
the tensor T built by the same quadrature. In rate-sum units, lag h in samples, ``a = dt/Tc``:

* GaussMarkov (interval means, per sigma^2): ``G(h) = -(Tc/dt)^2 (a|h| - 1 + e^{-a|h|})``;
* LowPass(a) adds to G_N the correction ``-a^(|h|+1) / ((1 - a^2) dt)`` (per N^2);
* MovingAverage(L) adds ``(|h| - dt D(h)) / (2 dt) - (L^2 - 1) / (6 L dt)`` for ``|h| < L``
  (0 beyond), ``D(h) = sum_{|j|<|h|} (|h| - |j|)(L - |j|) / (L^2 dt)``; L <= 16 so that the
  correction lies in the exactly summed lags (16) around each breakpoint.

A term's shape (Tc, a) changes its tensor columns, which are built once at a *plug-in* shape
(the start, then rebuilt once at the maximum of the likelihood); between, the columns are
scaled per tau by ``w_ci = mu_ci(theta) / mu_ci(plug-in)``, the ratio of the term's mean to
the mean the tensor was built for (exact for the five, whose shape is fixed, and at the
plug-in shape). Tested against the Toeplitz form ``2 tr(A S A S)`` at the plug-in shape.

Covariance, the sinusoid. A random-phase sinusoid is not Gaussian: given its phase it is a
deterministic signal, and the AVAR estimate converges to its curve as the record grows (the
Gaussian formula would give it O(1) relative scatter at any length). The likelihood treats it
as a deterministic mean: (i) it adds its exact AVAR ``A^2 sin^4(pi f0 tau)/(pi f0 tau)^2`` to
the mean; (ii) its cross term with the Gaussian noise, ``4 s^T A_i S A_j s``, is approximated
by inflating the Gaussian covariance as if the sinusoid's share were white at that tau,
``V_ij <- V_ij sqrt((1 + 2 r_i)(1 + 2 r_j))`` with ``r_i = mu_sin,i / mu_gauss,i`` (exact for
white noise under a flat second-difference response; an approximation otherwise); (iii) its
own phase scatter, ``Var = mu_sin,i^2 (sin(M_i w) / (M_i sin w))^2 / 2`` with ``w = 2 pi f0 dt``
and M_i terms, is added on the diagonal. Calibration of this treatment is measured by
simulation (benchmarks/study_real_sensors.py, tests/test_avar_model.py).

Priors (log-uniform in each parameter, on the box):

* the five: :func:`noisefit.priors.default_prior` (bounds and knee from the curve);
* ``GaussMarkov.sigma`` and ``Sinusoid.A``: ``[0.01 sqrt(min avar), 10 sqrt(max avar)]`` [u]
  (a GM's AVAR peaks at 0.381 sigma^2, a sinusoid's at 0.525 A^2);
* ``GaussMarkov.Tc``: ``[dt, T/2]`` s (T the record length);
* ``Sinusoid.f0``: ``[4/T, 0.5/dt]`` Hz (a period longer than a quarter of the record is a
  drift; above Nyquist the interval means alias);
* ``LowPass.a``: ``[1e-3, 0.995]``.

Model choice (:func:`choose_model`, ``components="auto"``). Start from eq. (14) (all of
"QNBKR"), fit it at the maximum of the exact likelihood (log posterior mode with the priors
above), and add, one at a time, the candidate (a LowPass filter, a MovingAverage filter with
L = 2..16 picked by the start's grid, a Sinusoid, a GaussMarkov)
that lowers the Bayesian information criterion ``BIC = -2 log L_max + k ln(n_tau)`` most;
accept it only if ``BIC`` falls by at least ``AUTO_DELTA_BIC = 10`` ("very strong" on Kass
and Raftery's scale; the look-elsewhere effect of f0 and Tc needs the margin) and the current
model's predictive check at its maximum flags misfit (p < MISFIT_P) at some tau, or the BIC
falls by ``2 AUTO_DELTA_BIC`` (a feature can be fitted well enough to pass every per-tau test
while the whole curve still rejects it). Repeat with the remaining candidates (a second
Sinusoid or GaussMarkov may be added). The reason for each decision is kept in
``AvarModelFit.selection``.
"""

from __future__ import annotations

import dataclasses
import math
import time
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import scipy.optimize
import scipy.special
import scipy.stats

from noisefit import theory
from noisefit.avar_likelihood import _A, _c_smooth, _npairs, _npairs_lin, _pair_points, _quant_lags, _zscore
from noisefit.params import NAMES, NoiseParams
from noisefit.priors import LogUniformPrior, default_prior

__all__ = ["AvarModel", "ModelLikelihood", "ModelPredictive", "AvarModelFit", "Selection",
           "choose_model", "model_tensor", "EXTRA_PARAMS", "AUTO_DELTA_BIC", "AUTO_CANDIDATES",
           "param_unit"]

EXTRA_PARAMS = {"GaussMarkov": ("sigma", "Tc"), "Sinusoid": ("A", "f0"), "LowPass": ("a",),
                "MovingAverage": ()}
"""The sampled parameters of each extra term (MovingAverage's L is given, not sampled)."""

AUTO_DELTA_BIC = 10.0
AUTO_CANDIDATES = ("LowPass", "MovingAverage", "Sinusoid", "GaussMarkov")
MA_MAX_L = 16
GM_PEAK = 0.381      # max over tau of the GM AVAR / sigma^2 (at tau = 1.89 Tc)
SIN_PEAK = 0.525     # max of sin^4(x)/x^2 (x = 1.166)


def param_unit(name: str, units: str | None) -> str:
    """Unit of a dotted extra parameter (``u`` replaced by the data's rate units)."""
    field = name.split(".", 1)[1]
    u = units or "u"
    return {"sigma": u, "A": u, "Tc": "s", "f0": "Hz", "a": "1"}.get(field, "")


# ------------------------------------------------------------------------------------------
# the model
# ------------------------------------------------------------------------------------------

def _as_term(t, dt):
    if isinstance(t, str):
        if t == "GaussMarkov":
            return theory.GaussMarkov(1.0, 10 * dt)
        if t == "Sinusoid":
            return theory.Sinusoid(1.0, 0.1 / dt)
        if t == "LowPass":
            return theory.LowPass(0.5)
        if t == "MovingAverage":
            return theory.MovingAverage(2)   # L chosen by the start's grid (2..16)
        raise ValueError(f"extra term {t!r}: use 'GaussMarkov', 'Sinusoid', 'LowPass' or a "
                         "theory term such as theory.MovingAverage(4)")
    (t,) = theory.check_extra((t,))
    if isinstance(t, theory.MovingAverage) and t.L > MA_MAX_L:
        raise ValueError(f"MovingAverage(L={t.L}): the AVAR likelihood handles L <= {MA_MAX_L}")
    return t


@dataclasses.dataclass(frozen=True)
class AvarModel:
    """Static description of a model: ``components`` (sampled letters of QNBKR, NAMES order)
    and ``extra`` (theory terms; their float fields are the start / plug-in values, a
    MovingAverage's L is fixed). ``names``: the sampled parameters, the five first."""

    components: tuple
    extra: tuple = ()

    @classmethod
    def make(cls, components, extra, dt) -> AvarModel:
        from noisefit.params import parse_components

        comps = tuple(parse_components(components))
        terms = tuple(_as_term(t, dt) for t in (extra or ()))
        theory.check_extra(terms)
        if any(t.IS_FILTER for t in terms) and "N" not in comps:
            raise ValueError("a filter (LowPass, MovingAverage) acts on the white noise N: keep N "
                             "in components")
        return cls(comps, terms)

    @property
    def keys(self) -> tuple:
        """One key per extra term (``GaussMarkov``, ``GaussMarkov_2``, ``LowPass``, ...)."""
        seen: dict[str, int] = {}
        out = []
        for t in self.extra:
            seen[t.KIND] = seen.get(t.KIND, 0) + 1
            out.append(t.KIND if seen[t.KIND] == 1 else f"{t.KIND}_{seen[t.KIND]}")
        return tuple(out)

    @property
    def extra_names(self) -> tuple:
        return tuple(f"{k}.{f}" for k, t in zip(self.keys, self.extra) for f in EXTRA_PARAMS[t.KIND])

    @property
    def names(self) -> tuple:
        return self.components + self.extra_names

    def label(self) -> str:
        """e.g. ``QNBKR + LowPass + Sinusoid``."""
        parts = ["".join(self.components)]
        for t in self.extra:
            parts.append(f"MovingAverage(L={t.L})" if isinstance(t, theory.MovingAverage) else t.KIND)
        return " + ".join(parts)

    def terms_at(self, values: dict) -> tuple:
        """The extra terms with the parameter values `values` (name -> linear value)."""
        out = []
        for k, t in zip(self.keys, self.extra):
            kw = {f: values.get(f"{k}.{f}", getattr(t, f)) for f in EXTRA_PARAMS[t.KIND]}
            out.append(t if not kw else type(t)(**{f: float(v) for f, v in kw.items()}))
        return tuple(out)

    def with_terms(self, terms) -> AvarModel:
        return AvarModel(self.components, tuple(terms))


# ------------------------------------------------------------------------------------------
# generalised covariances of the extra Gaussian terms, and the tensor
# ------------------------------------------------------------------------------------------

def _ma_corr(h, L, dt):
    """MovingAverage(L) correction to G_N (per N^2), |h| < L, else 0 (exact integers)."""
    h = np.abs(np.rint(np.asarray(h, dtype=float))).astype(np.int64)
    out = np.zeros(h.shape, dtype=np.longdouble)
    inside = h < L
    hs = h[inside]
    # L^2 dt D(h) = sum_{|j|<h} (h-|j|)(L-|j|) = h L + 2 sum_{j=1}^{h-1} (h-j)(L-j)
    j1 = hs - 1
    s = hs * L + 2 * (j1 * hs * L - (hs + L) * j1 * hs // 2 + j1 * hs * (2 * hs - 1) // 6)
    D = s.astype(np.longdouble) / (L * L)
    out[inside] = (hs - D) / (2.0 * dt) - (L * L - 1) / (6.0 * L * dt)
    return out


def _gm_gcov(h, Tc, dt):
    a = dt / Tc
    ah = a * np.abs(np.asarray(h, dtype=np.longdouble))
    return -(Tc / dt) ** 2 * (ah - 1.0 + np.exp(-ah))


def _gm_far(h, Tc, dt):
    a = dt / Tc
    return -(Tc / dt) ** 2 * np.exp(-a * np.abs(np.asarray(h, dtype=np.longdouble)))


def _lp_corr(h, a, dt):
    h = np.abs(np.asarray(h, dtype=float))
    cut = 1e3 if a <= 0 else min(1e3, 50.0 / max(-math.log(a), 1e-12))
    out = np.zeros(h.shape)
    near = h < cut
    out[near] = -np.power(a, h[near] + 1.0) / ((1.0 - a * a) * dt)
    return out


def _lp_unit_np(a, m, dt):
    """AVAR per N^2 of LowPass(a)-filtered white noise at m (NumPy; the AR(1) formula)."""
    m = np.asarray(m, dtype=float)
    return (m * (1 - a * a) - 3 * a + 4 * a ** (m + 1) - a ** (2 * m + 1)) / (
        m * m * dt * (1 - a * a))


def _c_extra(lag, mi, mj, kind, par, dt):
    """C_ij(lag) = sum_pq a_p a_q G(lag + o_j[q] - o_i[p]) for one extra Gaussian column."""
    oi = np.array([0, mi, 2 * mi], dtype=float)
    oj = np.array([0, mj, 2 * mj], dtype=float)
    e = oj[None, :] - oi[:, None]
    aa = _A[:, None] * _A[None, :]
    lag = np.asarray(lag, dtype=float)
    out = np.zeros(lag.size)
    if kind == "GaussMarkov":
        inside = (lag >= -2 * mj - 1) & (lag <= 2 * mi + 1)
        args = lag[inside, None, None].astype(np.longdouble) + e[None]
        out[inside] = np.sum(aa * _gm_gcov(args, par, dt), axis=(1, 2), dtype=np.longdouble)
        args = lag[~inside, None, None] + e[None]
        out[~inside] = np.sum(aa * _gm_far(args, par, dt), axis=(1, 2), dtype=np.longdouble)
    elif kind == "LowPass":
        args = lag[:, None, None] + e[None]
        out[:] = np.sum(aa * _lp_corr(args, par, dt), axis=(1, 2), dtype=np.longdouble)
    elif kind == "MovingAverage":
        args = lag[:, None, None] + e[None]
        out[:] = np.sum(aa * _ma_corr(args, par, dt), axis=(1, 2), dtype=np.longdouble)
    else:
        raise ValueError(kind)
    return out


def _columns(model: AvarModel):
    """(filter (kind, par) or None, [(kind, Tc) per GaussMarkov]) at the model's plug-in shapes."""
    filt, gms = None, []
    for t in model.extra:
        if isinstance(t, theory.LowPass):
            filt = ("LowPass", float(t.a))
        elif isinstance(t, theory.MovingAverage):
            filt = ("MovingAverage", int(t.L))
        elif isinstance(t, theory.GaussMarkov):
            gms.append(("GaussMarkov", float(t.Tc)))
    return filt, gms


def model_tensor(m, n_samples: int, dt: float, model: AvarModel) -> np.ndarray:
    """Covariance tensor (n_tau, n_tau, 5 + g, 5 + g) of the overlapping AVAR estimates for
    the Gaussian components Q, N (filtered by the model's filter at its plug-in shape), B, K,
    R (its cross terms) and the model's g GaussMarkov terms (unit sigma, plug-in Tc), in that
    order: ``Cov(avar_i, avar_j) = sum_cd v_c v_d T[i, j, c, d]`` with v the squared
    amplitudes. Same quadrature as :func:`noisefit.avar_likelihood.covariance_tensor`."""
    m = np.asarray(m, dtype=np.int64).ravel()
    n = int(n_samples)
    if m.size == 0 or np.any(m < 1) or np.any(n - 2 * m + 1 < 1):
        raise ValueError(f"model_tensor: every m must satisfy 1 <= m <= (n-1)/2 for n = {n}")
    filt, gms = _columns(model)
    ncomp = 5 + len(gms)
    k = m.size
    Mv = n - 2 * m + 1
    norm = 2.0 * m.astype(float) ** 2 * Mv
    T = np.zeros((k, k, ncomp, ncomp))
    iQ, iR = 0, 4
    smooth = [1, 2, 3] + list(range(5, ncomp))          # N, B, K, GM...

    def cols(lag, mi, mj):
        C = _c_smooth(lag, mi, mj, dt)                   # N, B, K
        rows = [C[0], C[1], C[2]]
        if filt is not None:
            rows[0] = rows[0] + _c_extra(lag, mi, mj, filt[0], filt[1], dt)
        for kind, Tc in gms:
            rows.append(_c_extra(lag, mi, mj, kind, Tc, dt))
        return np.stack(rows)

    for i in range(k):
        for j in range(i, k):
            mi, mj, Mi, Mj = int(m[i]), int(m[j]), int(Mv[i]), int(Mv[j])
            lags, w, _ = _pair_points(mi, mj, Mi, Mj)
            C = cols(lags, mi, mj)
            wn = w * _npairs_lin(lags, Mi, Mj)
            S = (C * wn) @ C.T
            S1 = C @ wn
            bq, cq = _quant_lags(mi, mj, dt)
            ok = (bq >= -(Mi - 1)) & (bq <= Mj - 1)
            bq, cq = bq[ok], cq[ok]
            npq = _npairs(bq, Mi, Mj)
            Cb = cols(bq, mi, mj)
            SQ = np.zeros((ncomp, ncomp))
            SQ1 = np.zeros(ncomp)
            for a_, ia in enumerate(smooth):
                SQ1[ia] = S1[a_]
                for b_, ib in enumerate(smooth):
                    SQ[ia, ib] = S[a_, b_]
                v = np.sum(npq * cq * Cb[a_])
                SQ[iQ, ia] = SQ[ia, iQ] = v
            SQ[iQ, iQ] = np.sum(npq * cq * cq)
            SQ1[iQ] = np.sum(npq * cq)
            Tij = 2.0 * SQ / (norm[i] * norm[j])
            ramp = 2.0 * dt**2 * float(mi) ** 2 * float(mj) ** 2 * SQ1 / (norm[i] * norm[j])
            Tij[iR, :] += ramp
            Tij[:, iR] += ramp
            Tij[iR, iR] = 0.0
            T[i, j] = Tij
            T[j, i] = Tij
    return T


def toeplitz_covariance(m, n_samples: int, dt: float, params: NoiseParams, extra=()) -> np.ndarray:
    """Brute-force ``2 tr(A_i S A_j S)`` for the Gaussian part (no R, no Sinusoid) of a short
    record (n_samples up to a few hundred): the oracle of :func:`model_tensor`'s tests."""
    n = int(n_samples)
    h = np.arange(n)
    r = np.zeros(n)
    p = params.filled()
    terms = theory.check_extra(extra)
    filt = [t for t in terms if t.IS_FILTER]
    if p.N:
        r += (np.asarray(theory.extra_autocovariance(filt[0], h, dt=dt)) * p.N**2 if filt
              else np.where(h == 0, p.N**2 / dt, 0.0))
    if p.Q:
        r += p.Q**2 / dt**2 * np.select([h == 0, h == 1], [2.0, -1.0], 0.0)
    if p.K:  # interval means of a Wiener rate: not stationary; build the covariance directly
        pass
    for t in terms:
        if isinstance(t, theory.GaussMarkov):
            r += np.asarray(theory.extra_autocovariance(t, h, dt=dt))
    S = r[np.abs(np.subtract.outer(h, h))]
    if p.B:
        raise ValueError("toeplitz_covariance: flicker is not stationary; leave B out")
    A = []
    for mm in np.asarray(m, dtype=int):
        w = np.zeros((n - 2 * mm + 1, n))
        for kk in range(n - 2 * mm + 1):
            w[kk, kk:kk + mm] = -1.0 / mm
            w[kk, kk + mm:kk + 2 * mm] = 1.0 / mm
        A.append(w.T @ w / (2 * w.shape[0]))
    return np.array([[2 * np.trace(Ai @ S @ Aj @ S) for Aj in A] for Ai in A])


# ------------------------------------------------------------------------------------------
# the likelihood (JAX)
# ------------------------------------------------------------------------------------------

# One generic layout, so that the likelihood compiles once per number of taus whatever the
# model: the five, LowPass.a, two GaussMarkov (sigma, Tc), two Sinusoid (A, f0).
_FULL = ("Q", "N", "B", "K", "R", "LowPass.a", "GaussMarkov.sigma", "GaussMarkov.Tc",
         "GaussMarkov_2.sigma", "GaussMarkov_2.Tc", "Sinusoid.A", "Sinusoid.f0",
         "Sinusoid_2.A", "Sinusoid_2.f0")
_MAX_GM = 2
_MAX_SIN = 2


def _layout(model: AvarModel, tau, dt):
    """Arrays that place a model in the generic layout: P (d, 14) placement of the sampled
    log10 values, xfix (14,) log10 defaults, on (14,) amplitude switches, filt (0 none, 1
    LowPass, 2 MovingAverage), ma_unit (n_tau,) the MovingAverage N curve per N^2."""
    names = model.names
    if sum(isinstance(t, theory.GaussMarkov) for t in model.extra) > _MAX_GM or \
            sum(isinstance(t, theory.Sinusoid) for t in model.extra) > _MAX_SIN:
        raise ValueError(f"at most {_MAX_GM} GaussMarkov and {_MAX_SIN} Sinusoid terms")
    P = np.zeros((len(names), len(_FULL)))
    for r, n in enumerate(names):
        P[r, _FULL.index(n)] = 1.0
    xfix = np.zeros(len(_FULL))
    xfix[_FULL.index("LowPass.a")] = math.log10(0.5)
    for n in ("GaussMarkov.Tc", "GaussMarkov_2.Tc"):
        xfix[_FULL.index(n)] = math.log10(10 * dt)
    for n in ("Sinusoid.f0", "Sinusoid_2.f0"):
        xfix[_FULL.index(n)] = math.log10(0.1 / dt)
    xfix = xfix * (1.0 - P.sum(axis=0))
    on = np.zeros(len(_FULL))
    for n in model.components:
        on[NAMES.index(n)] = 1.0
    filt = 0.0
    m = np.rint(np.asarray(tau) / dt).astype(np.int64)
    ma_unit = 1.0 / (m * dt)
    for k, t in zip(model.keys, model.extra):
        if isinstance(t, theory.LowPass):
            filt = 1.0
        elif isinstance(t, theory.MovingAverage):
            filt = 2.0
            ma_unit = theory._moving_average_unit(m, t.L) / dt
        elif isinstance(t, theory.GaussMarkov):
            on[_FULL.index(f"{k}.sigma")] = 1.0
        elif isinstance(t, theory.Sinusoid):
            on[_FULL.index(f"{k}.A")] = 1.0
    return P, xfix, on, filt, np.asarray(ma_unit, dtype=float)


def _moments_jax(xf, on, filt, ma_unit, tau, m, bunit, dt, Mv, U0, T0):
    p10 = 10.0 ** xf
    v = on * p10**2
    white = 1.0 / tau
    lp = theory._low_pass_unit(p10[5], m) / dt
    n_unit = jnp.where(filt == 1.0, lp, jnp.where(filt == 2.0, ma_unit, white))
    mus = [v[0] * 3.0 / tau**2, v[1] * n_unit, v[2] * bunit, v[3] * tau / 3.0,
           v[4] * tau**2 / 2.0]
    for j in range(_MAX_GM):
        mus.append(v[6 + 2 * j] * theory._gm_continuous_unit(tau / p10[7 + 2 * j]))
    mu_g = jnp.stack(mus, axis=1)
    w = mu_g / U0
    V = jnp.einsum("ijcd,ic,jd->ij", T0, w, w)
    mean_g = jnp.sum(mu_g, axis=1)
    ms = jnp.zeros_like(mean_g)
    for j in range(_MAX_SIN):
        A2, f0 = v[10 + 2 * j], p10[11 + 2 * j]
        xx = math.pi * f0 * tau
        s = A2 * jnp.sin(xx) ** 4 / xx**2
        wdt = 2.0 * math.pi * f0 * dt
        sw = jnp.sin(wdt)
        ok = jnp.abs(sw) > 1e-9
        ratio = jnp.where(ok, jnp.sin(Mv * wdt) / (Mv * jnp.where(ok, sw, 1.0)), 1.0)
        V = V + jnp.diag(0.5 * s**2 * ratio**2)
        ms = ms + s
    infl = jnp.sqrt(1.0 + 2.0 * ms / mean_g)
    V = V * infl[:, None] * infl[None, :]
    return mean_g + ms, V


def _loglik(x, avar, ex_idx, *args):
    mu, V = _moments_jax(x, *args)
    var = jnp.diagonal(V)
    sd = jnp.sqrt(var)
    R = V / (sd[:, None] * sd[None, :])
    k = mu * mu / var
    scale = var / mu
    xs = avar / scale
    log_pdf = ((k - 1.0) * jnp.log(avar) - xs - jax.scipy.special.gammaln(k) - k * jnp.log(scale))
    z = _zscore(k, xs, ex_idx)
    L = jnp.linalg.cholesky(R)
    y = jax.scipy.linalg.solve_triangular(L, z, lower=True)
    total = (-0.5 * jnp.dot(y, y) - jnp.sum(jnp.log(jnp.diagonal(L))) + 0.5 * jnp.dot(z, z)
             + jnp.sum(log_pdf))
    return jnp.where(jnp.isfinite(total), total, -jnp.inf)


_batch = jax.jit(jax.vmap(_loglik, in_axes=(0,) + (None,) * 12))
_value_grad = jax.jit(jax.value_and_grad(_loglik))
_moments_batch = jax.jit(jax.vmap(_moments_jax, in_axes=(0,) + (None,) * 10))


@dataclasses.dataclass(frozen=True, eq=False)
class ModelLikelihood:
    """Gamma-copula likelihood of an AVAR curve under an :class:`AvarModel` (module
    docstring). ``names`` the sampled parameters (log10 values are the argument). Every model
    shares one compiled function per number of taus (a generic layout of all terms)."""

    model: AvarModel
    tau: np.ndarray
    m: np.ndarray
    n_samples: int
    dt: float
    T0: np.ndarray
    U0: np.ndarray
    avar: np.ndarray | None
    _dev: Any = dataclasses.field(default=None, repr=False)

    @property
    def names(self) -> tuple:
        return self.model.names

    @classmethod
    def build(cls, model: AvarModel, tau, n_samples: int, dt: float, avar=None) -> ModelLikelihood:
        tau = np.asarray(tau, dtype=float).ravel()
        m = np.rint(tau / dt).astype(np.int64)
        T = model_tensor(m, n_samples, dt, model)
        ncomp = 5 + _MAX_GM
        T0 = np.zeros((m.size, m.size, ncomp, ncomp))
        T0[:, :, : T.shape[2], : T.shape[3]] = T
        p1 = NoiseParams(1.0, 1.0, 1.0, 1.0, 1.0)
        filt = [t for t in model.extra if t.IS_FILTER]
        comp = theory.component_avar(p1, m * dt, dt=dt, extra=tuple(filt))
        cols = [np.asarray(comp[n], dtype=float) for n in NAMES]
        for t in model.extra:
            if isinstance(t, theory.GaussMarkov):
                cols.append(np.asarray(theory.extra_avar(theory.GaussMarkov(1.0, float(t.Tc)),
                                                         m * dt, dt=dt), dtype=float))
        while len(cols) < ncomp:
            cols.append(np.ones(m.size))
        U0 = np.stack(cols, axis=1)
        if avar is not None:
            avar = np.asarray(avar, dtype=float).ravel()
        return cls(model, m * dt, m, int(n_samples), float(dt), T0, U0, avar)

    def _args(self):
        if self._dev is None:
            P, xfix, on, filt, ma = _layout(self.model, self.tau, self.dt)
            Mv = (self.n_samples - 2 * self.m + 1).astype(float)
            object.__setattr__(self, "_place", (P, xfix))
            args = (jnp.asarray(on), jnp.asarray(filt),
                    jnp.asarray(ma), jnp.asarray(self.tau), jnp.asarray(self.m, dtype=jnp.float64),
                    jnp.asarray(theory.flicker_unit(self.m)), float(self.dt), jnp.asarray(Mv),
                    jnp.asarray(self.U0), jnp.asarray(self.T0))
            obs = None if self.avar is None else jnp.asarray(self.avar)
            object.__setattr__(self, "_dev", (obs, jnp.arange(self.tau.size, dtype=jnp.int32),
                                              args))
        return self._dev

    def _full(self, x):
        P, xfix = self._place
        return np.asarray(x, dtype=float) @ P + xfix

    def batch(self, x) -> np.ndarray:
        """(W, d) log10 parameters -> (W,) log L (-inf where not finite)."""
        obs, ex, args = self._args()
        return np.asarray(_batch(jnp.asarray(self._full(x)), obs, ex, *args))

    def __call__(self, x):
        x = np.asarray(x, dtype=float)
        return float(self.batch(x[None])[0]) if x.ndim == 1 else self.batch(x)

    def value_and_grad(self, x):
        obs, ex, args = self._args()
        v, g = _value_grad(jnp.asarray(self._full(x)), obs, ex, *args)
        return float(v), self._place[0] @ np.asarray(g)

    # ---- NumPy side, linear parameters theta (S, d) in names order ---------------------
    def moments(self, theta):
        """Mean (S, n_tau) and covariance (S, n_tau, n_tau) at linear parameters (S, d)."""
        theta = np.atleast_2d(np.asarray(theta, dtype=float))
        _, _, args = self._args()
        x = self._full(np.log10(np.maximum(theta, 1e-300)))
        mu, V = _moments_batch(jnp.asarray(x), *args)
        return np.asarray(mu), np.asarray(V)

    def marginal_cdf(self, theta, obs):
        mu, V = self.moments(theta)
        var = np.diagonal(V, axis1=1, axis2=2)
        return scipy.special.gammainc(mu * mu / var, np.asarray(obs)[None, :] * mu / var)

    def replicate(self, theta, seed=None):
        from noisefit.validation import as_generator

        rng = as_generator(seed)
        mu, V = self.moments(theta)
        var = np.diagonal(V, axis1=1, axis2=2)
        sd = np.sqrt(var)
        R = V / (sd[:, :, None] * sd[:, None, :]) + 1e-12 * np.eye(V.shape[1])[None]
        L = np.linalg.cholesky(R)
        z = np.einsum("sij,sj->si", L, rng.standard_normal(mu.shape))
        k = mu * mu / var
        scale = var / mu
        lower = scipy.stats.gamma.ppf(scipy.special.ndtr(z), k)
        upper = scipy.stats.gamma.isf(scipy.special.ndtr(-z), k)
        return np.where(z < 0, lower, upper) * scale

    def components(self, theta_row, tau=None) -> dict:
        """Each term's AVAR at one linear parameter row (names order): name -> (n_tau,)."""
        vals = dict(zip(self.names, np.asarray(theta_row, dtype=float)))
        p = NoiseParams(**{n: vals.get(n, 0.0) for n in NAMES})
        terms = self.model.terms_at(vals)
        tau = self.tau if tau is None else np.asarray(tau, dtype=float)
        comp = theory.component_avar(p, tau, dt=self.dt, extra=terms)
        return {k: np.asarray(v, dtype=float) for k, v in comp.items()}


# ------------------------------------------------------------------------------------------
# priors, starts, maximum
# ------------------------------------------------------------------------------------------

def model_prior(av, model: AvarModel, base: LogUniformPrior | None = None) -> LogUniformPrior:
    """The default prior of a model (module docstring)."""
    base = default_prior(av, model.components) if base is None else base.subset(model.components)
    avar = np.asarray(av.avar, dtype=float)
    T = av.n_samples * av.dt
    amp = (0.01 * math.sqrt(avar.min()), 10.0 * math.sqrt(avar.max()))
    bounds, knee = dict(base.bounds), dict(base.knee)
    for key, t in zip(model.keys, model.extra):
        if isinstance(t, theory.GaussMarkov):
            bounds[f"{key}.sigma"] = amp
            bounds[f"{key}.Tc"] = (av.dt, T / 2)
        elif isinstance(t, theory.Sinusoid):
            bounds[f"{key}.A"] = amp
            bounds[f"{key}.f0"] = (4.0 / T, 0.5 / av.dt)
        elif isinstance(t, theory.LowPass):
            bounds[f"{key}.a"] = (1e-3, 0.995)
    return LogUniformPrior({n: bounds[n] for n in model.names}, knee)


def _design(av, model, shapes):
    """Unit mean curves (n_tau, d_amp) of each amplitude at fixed shapes."""
    tau = np.asarray(av.tau, float)
    m = np.rint(tau / av.dt).astype(np.int64)
    comp = {"Q": 3.0 / tau**2, "N": 1.0 / tau, "B": theory.flicker_unit(m), "K": tau / 3.0,
            "R": tau**2 / 2.0}
    for t in shapes:
        if isinstance(t, theory.LowPass):
            comp["N"] = _lp_unit_np(float(t.a), m, av.dt)
        elif isinstance(t, theory.MovingAverage):
            comp["N"] = theory._moving_average_unit(m, t.L) / av.dt
    cols = [np.asarray(comp[n], float) for n in model.components]
    for t in shapes:
        if isinstance(t, theory.GaussMarkov):
            r = tau / float(t.Tc)
            cols.append(np.where(r < 1e-3, r / 3.0, (2 * r - 3 + 4 * np.exp(-r) - np.exp(-2 * r))
                                 / np.maximum(r, 1e-300) ** 2))
        elif isinstance(t, theory.Sinusoid):
            x = math.pi * float(t.f0) * tau
            cols.append(np.sin(x) ** 4 / x**2)
    return np.stack(cols, axis=1)


def _grid_start(av, model: AvarModel, prior: LogUniformPrior, fixed_l: bool = False):
    """Shapes (Tc, f0, a) from a grid, amplitudes from a weighted NNLS of the mean curve
    (weights 1 / (avar sqrt(2/edf))), keeping the best weighted residual. Returns
    (log10 start in names order, shape terms, residual)."""
    tau = np.asarray(av.tau, float)
    avar = np.asarray(av.avar, float)
    edf = np.asarray(av.edf, float)
    sig = avar * np.sqrt(2.0 / np.where(np.isfinite(edf) & (edf > 0), edf, 1.0))
    grids = []
    for key, t in zip(model.keys, model.extra):
        if isinstance(t, theory.GaussMarkov):
            lo, hi = prior.bounds[f"{key}.Tc"]
            g = np.unique(np.clip(np.concatenate([tau / 1.89, tau / 4, tau]), lo * 1.01, hi * 0.99))
            grids.append([theory.GaussMarkov(1.0, float(v)) for v in g])
        elif isinstance(t, theory.Sinusoid):
            lo, hi = prior.bounds[f"{key}.f0"]
            base = np.concatenate([0.371 / tau, 0.371 / tau * 2 ** 0.5, 0.5 / av.dt * np.array(
                [0.5, 0.7, 0.9, 0.99])])
            g = np.unique(np.clip(base, lo * 1.01, hi * 0.99))
            grids.append([theory.Sinusoid(1.0, float(v)) for v in g])
        elif isinstance(t, theory.LowPass):
            grids.append([theory.LowPass(v) for v in (0.01, 0.1, 0.25, 0.4, 0.55, 0.7, 0.8, 0.9,
                                                       0.95, 0.98)])
        elif isinstance(t, theory.MovingAverage) and t.L == 2 and not fixed_l:
            grids.append([theory.MovingAverage(L) for L in range(2, MA_MAX_L + 1)])
        else:
            grids.append([t])
    best = (np.inf, None, None)
    combos = [[]]
    for g in grids:   # grid product, pruned: at most a few hundred combinations
        combos = [c + [t] for c in combos for t in g]
    for shapes in combos:
        X = _design(av, model, shapes)
        coef, _ = scipy.optimize.nnls(X / sig[:, None], avar / sig)
        res = float(np.sum(((X @ coef - avar) / sig) ** 2))
        if res < best[0]:
            best = (res, shapes, coef)
    res, shapes, coef = best
    vals = {}
    k = 0
    for n in model.components:
        vals[n] = math.sqrt(coef[k]) if coef[k] > 0 else 0.0
        k += 1
    for key, t in zip(model.keys, shapes):
        if isinstance(t, theory.GaussMarkov):
            vals[f"{key}.sigma"] = math.sqrt(max(coef[k], 0.0))
            vals[f"{key}.Tc"] = float(t.Tc)
            k += 1
        elif isinstance(t, theory.Sinusoid):
            vals[f"{key}.A"] = math.sqrt(max(coef[k], 0.0))
            vals[f"{key}.f0"] = float(t.f0)
            k += 1
        elif isinstance(t, theory.LowPass):
            vals[f"{key}.a"] = float(t.a)
    lb = prior.log10_bounds
    x0 = []
    for r, n in enumerate(prior.names):
        v = vals.get(n, 0.0)
        x0.append(math.log10(v) if v > 0 else lb[r, 0] + 0.25 * (lb[r, 1] - lb[r, 0]))
    return prior.clip(np.array(x0), margin=0.01), model.with_terms(shapes).terms_at(vals), res


def _maximise(lik: ModelLikelihood, prior: LogUniformPrior, x0):
    """log posterior mode inside the prior box from x0 (L-BFGS-B, JAX gradient)."""
    lb = prior.log10_bounds

    def f(x):
        v, g = lik.value_and_grad(x)
        lp = float(prior.logpdf(x))
        if not (math.isfinite(v) and math.isfinite(lp)):
            return 1e300, np.zeros_like(x)
        h = 1e-6   # prior gradient by differences (knee shapes)
        gp = np.array([(prior.logpdf(np.where(np.arange(x.size) == k, x + h, x)) - lp) / h
                       if x[k] + h <= lb[k, 1] else 0.0 for k in range(x.size)])
        return -(v + lp), -(g + gp)

    x0 = prior.clip(np.asarray(x0, float), margin=1e-6)
    res = scipy.optimize.minimize(f, x0, jac=True, method="L-BFGS-B",
                                  bounds=[tuple(b) for b in lb], options={"maxiter": 500})
    x = prior.clip(res.x, margin=1e-9)
    return x, float(lik(x))


class ModelMax(NamedTuple):
    """A model at the maximum of its likelihood: ``model`` (plug-in shapes at the maximum),
    ``likelihood`` (rebuilt there), ``prior``, ``x`` (log10, names order), ``loglik`` (at x),
    ``bic``, ``misfit_taus`` (s, the predictive check at x), ``seconds``."""

    model: AvarModel
    likelihood: ModelLikelihood
    prior: LogUniformPrior
    x: np.ndarray
    loglik: float
    bic: float
    misfit_taus: tuple
    seconds: float


def fit_max(av, model: AvarModel, prior: LogUniformPrior | None = None, x0=None, *,
            fixed_l: bool = False) -> ModelMax:
    """The model at the maximum of its exact likelihood (the plug-in shapes rebuilt once)."""
    from noisefit.results import MISFIT_P

    t0 = time.perf_counter()
    prior = model_prior(av, model) if prior is None else prior
    if x0 is None:
        x0, shapes, _ = _grid_start(av, model, prior, fixed_l)
        model = model.with_terms(shapes)
    lik = ModelLikelihood.build(model, av.tau, av.n_samples, av.dt, av.avar)
    x, ll = _maximise(lik, prior, x0)
    vals = dict(zip(model.names, 10.0 ** x))
    model = model.with_terms(model.terms_at(vals))
    lik = ModelLikelihood.build(model, av.tau, av.n_samples, av.dt, av.avar)
    x, ll = _maximise(lik, prior, x)
    c = lik.marginal_cdf(10.0 ** x[None], av.avar)[0]
    p = 2 * np.minimum(c, 1 - c)
    bad = tuple(float(t) for t in np.asarray(av.tau)[p < MISFIT_P])
    bic = -2.0 * ll + len(model.names) * math.log(len(av.tau))
    return ModelMax(model, lik, prior, x, ll, bic, bad, time.perf_counter() - t0)


class Selection(NamedTuple):
    """One step of :func:`choose_model`: ``model`` label, ``bic``, ``delta_bic`` against the
    model it extends, ``misfit_taus`` of that model, ``accepted``, ``reason``."""

    model: str
    bic: float
    delta_bic: float
    misfit_taus: tuple
    accepted: bool
    reason: str


def choose_model(av, components="QNBKR", candidates=AUTO_CANDIDATES, *,
                 delta_bic: float = AUTO_DELTA_BIC, max_terms: int = 3):
    """Forward selection of extra terms (module docstring). Returns (ModelMax of the chosen
    model, tuple of Selection steps)."""
    current = fit_max(av, AvarModel.make(components, (), av.dt))
    steps = [Selection(current.model.label(), current.bic, 0.0, current.misfit_taus, True,
                       "eq. (14), the starting model")]
    pool = list(candidates)
    while pool and len(current.model.extra) < max_terms:
        trials = []
        for cand in pool:
            if cand in ("LowPass", "MovingAverage") and any(t.IS_FILTER for t in current.model.extra):
                continue
            try:
                mdl = AvarModel.make(current.model.components, current.model.extra + (cand,), av.dt)
                trials.append((cand, fit_max(av, mdl)))
            except (ValueError, np.linalg.LinAlgError) as err:
                steps.append(Selection(f"{current.model.label()} + {cand}", math.nan, math.nan,
                                       current.misfit_taus, False, f"fit failed: {err}"))
        if not trials:
            break
        cand, best = min(trials, key=lambda t: t[1].bic)
        d = current.bic - best.bic
        for _c, tr in trials:
            if tr is not best:
                steps.append(Selection(tr.model.label(), tr.bic, current.bic - tr.bic,
                                       current.misfit_taus, False,
                                       f"not the best candidate (BIC {tr.bic:.1f} vs {best.bic:.1f})"))
        misfit = bool(current.misfit_taus)
        ok = d >= 2 * delta_bic or (d >= delta_bic and misfit)
        if ok:
            why = (f"BIC falls by {d:.1f} >= {delta_bic:g}" +
                   (f" and {current.model.label()} misfits at tau = "
                    + ", ".join(f"{t:.3g}" for t in current.misfit_taus) + " s" if misfit
                    else f" (>= {2 * delta_bic:g} without per-tau misfit)"))
        else:
            why = (f"BIC falls by only {d:.1f}" + ("" if d >= delta_bic else f" < {delta_bic:g}")
                   + ("" if misfit or d < delta_bic else
                      f" and {current.model.label()} passes its predictive check"))
        steps.append(Selection(best.model.label(), best.bic, d, current.misfit_taus, ok, why))
        if not ok:
            break
        current = best
        if cand in ("LowPass", "MovingAverage"):
            pool = [c for c in pool if c not in ("LowPass", "MovingAverage")]
    return current, tuple(steps)


# ------------------------------------------------------------------------------------------
# the posterior's fit info and predictive
# ------------------------------------------------------------------------------------------

class AvarModelFit(NamedTuple):
    """What the AVAR path did with a model beyond eq. (14) (``Posterior.fit``): ``tau_range``
    (s), ``n_tau_fit``, ``likelihood_build_seconds``, ``start``, ``model`` (label, e.g.
    ``QNBKR + LowPass + Sinusoid``), ``terms`` (the extra terms at the posterior median, as
    ``as_dict()``), ``chosen`` (the extra terms' kinds), ``selection`` (the steps of
    :func:`choose_model`, empty when the model was given), ``criterion`` (how it was chosen)."""

    tau_range: tuple
    n_tau_fit: int
    likelihood_build_seconds: float
    start: str
    model: str
    terms: tuple
    chosen: tuple
    selection: tuple
    criterion: str


@dataclasses.dataclass(frozen=True, eq=False)
class ModelPredictive:
    """Posterior predictive of the empirical AVAR under a model with extra terms (the same
    interface as :class:`noisefit.predictive.AvarPredictive`): ``theta`` (S, d) linear draws
    in ``likelihood.names`` order."""

    av: object
    theta: np.ndarray
    likelihood: ModelLikelihood
    tau_range: tuple | None = None
    _cache: dict = dataclasses.field(default_factory=dict, repr=False)

    def _draw(self, n, rng):
        total = self.theta.shape[0]
        idx = rng.choice(total, size=min(n, total), replace=n > total)
        return self.theta[idx]

    def band(self, tau=None, levels=(0.05, 0.5, 0.95), *, draws: int = 400, seed=0):
        from noisefit.results import PredictiveAVAR
        from noisefit.validation import as_generator, check_level

        levels = tuple(check_level(q, "levels", closed=True) for q in np.atleast_1d(levels))
        rng = as_generator(seed)
        theta = self._draw(draws, rng)
        lik = self.likelihood
        if tau is not None and not (np.shape(tau) == lik.tau.shape and np.allclose(tau, lik.tau)):
            lik = ModelLikelihood.build(lik.model, tau, lik.n_samples, lik.dt, None)
        mu, _ = lik.moments(theta)
        rep = lik.replicate(theta, rng)
        return PredictiveAVAR(tau=np.asarray(lik.tau), levels=levels,
                              model=np.quantile(mu, levels, axis=0),
                              replicated=np.quantile(rep, levels, axis=0))

    def check(self, *, draws: int = 1000, seed=0):
        from noisefit.predictive import _frame, _in_range
        from noisefit.validation import as_generator

        key = ("check", int(draws), int(seed))
        if key not in self._cache:
            rng = as_generator(seed)
            theta = self._draw(draws, rng)
            obs = np.asarray(self.av.avar, dtype=float)
            p_lower = self.likelihood.marginal_cdf(theta, obs).mean(axis=0)
            rep = self.likelihood.replicate(theta[: min(len(theta), 400)], rng)
            lo, hi = np.quantile(rep, [0.05, 0.95], axis=0)
            tau = np.asarray(self.av.tau, dtype=float)
            self._cache[key] = _frame(tau, obs, lo, hi, p_lower, _in_range(tau, self.tau_range))
        return self._cache[key].copy()

    def components(self) -> dict:
        """Each term's AVAR (u^2) at the posterior median, name -> (n_tau,) (plots)."""
        return self.likelihood.components(np.median(self.theta, axis=0))


def fit_posterior(av, mm: ModelMax, *, walkers, steps, max_steps, seed, progress, units, level,
                  selection=(), criterion="given"):
    """Sample the model of `mm` from its maximum and wrap a Posterior (method "avar")."""
    from noisefit.posterior import sample_posterior, upper_limits_from_avar

    lik = mm.likelihood
    post = sample_posterior(lik.batch, lik.names, mm.prior, mm.x, walkers=walkers, steps=steps,
                            max_steps=max_steps, seed=seed, progress=progress, method="avar",
                            units=units, level=level)
    theta = np.stack([np.asarray(post.samples[n], dtype=float) for n in lik.names], axis=1)
    med = dict(zip(lik.names, np.median(theta, axis=0)))
    terms = mm.model.terms_at(med)
    fit = AvarModelFit(tau_range=(float(av.tau[0]), float(av.tau[-1])), n_tau_fit=int(av.tau.size),
                       likelihood_build_seconds=mm.seconds, start="maximum of the exact likelihood",
                       model=mm.model.label(), terms=tuple(t.as_dict() for t in terms),
                       chosen=tuple(t.KIND for t in terms), selection=tuple(selection),
                       criterion=criterion)
    five = [n for n in lik.names if n in NAMES]
    upper = upper_limits_from_avar(post.samples, five, av, fit.tau_range)
    upper.update({n: False for n in lik.names if n not in NAMES})
    pred = ModelPredictive(av=av, theta=theta, likelihood=lik, tau_range=fit.tau_range)
    return dataclasses.replace(post, fit=fit, upper_limits=upper, predictive=pred, av=av)


def informing_taus(result, name: str, share: float = 0.3) -> np.ndarray:
    """The observed taus (s) that inform parameter `name` of `result`: where its term carries
    at least `share` of its largest share of the model AVAR (and at least 10% of the AVAR),
    at the result's point values. The AVAR path with extra terms uses its own components;
    other results the five-term curve of their params."""
    av = getattr(result, "av", None)
    pred = getattr(result, "predictive", None)
    if av is None and pred is not None:
        av = getattr(pred, "av", None)
    if av is None or name not in NAMES:
        return np.zeros(0)
    tau = np.asarray(av.tau, dtype=float)
    if isinstance(pred, ModelPredictive):
        comp = pred.components()
    else:
        p = result.params
        vals = {n: (getattr(p, n) or 0.0) for n in NAMES}
        comp = {k: np.asarray(v, float) for k, v in
                theory.component_avar(NoiseParams(**vals), tau, dt=av.dt).items()}
    total = sum(comp.values())
    frac = np.asarray(comp[name], float) / np.where(total > 0, total, 1.0)
    if not np.any(frac > 0):
        return np.zeros(0)
    sel = (frac >= share * frac.max()) & (frac >= 0.1)
    if not sel.any():
        sel = frac == frac.max()
    return tau[sel]


def assessability(result, name: str) -> tuple[bool, str, tuple]:
    """(assessable, reason, misfit taus that inform `name`) from the result's predictive
    check: not assessable when the check flags misfit at a tau that informs the parameter."""
    pred = getattr(result, "predictive", None)
    if pred is None:
        return True, "", ()
    try:
        chk = pred.check()
    except (ValueError, np.linalg.LinAlgError) as err:
        # a check that cannot run cannot vouch for the model: no confident verdict on it
        return False, f"the predictive check could not run ({err})", ()
    bad = np.asarray(chk["tau"][chk["misfit"].astype(bool)], dtype=float)
    if bad.size == 0:
        return True, "", ()
    inf = informing_taus(result, name)
    hit = [float(t) for t in bad if np.any(np.isclose(inf, t, rtol=1e-9))]
    if not hit:
        return True, "", ()
    reason = ("the model fails its predictive check (p < 0.01) at tau = "
              + ", ".join(f"{t:.3g}" for t in hit) + f" s, where {name} is decided")
    return False, reason, tuple(hit)


def extra_summary_rows(post, level) -> list[dict]:
    """summary() rows for the dotted extra parameters (with their units)."""
    rows = []
    iv = post.interval(level)
    for n in post.names:
        if n in NAMES:
            continue
        rows.append({"parameter": n, "unit": param_unit(n, post.units),
                     "median": float(np.median(post.samples[n])), "lo": iv[n][0], "hi": iv[n][1],
                     "upper_limit": False})
    return rows


def is_model_fit(fit) -> bool:
    return isinstance(fit, AvarModelFit)
