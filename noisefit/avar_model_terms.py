"""The static description of an AVAR model beyond eq. (14): its components and extra terms.

A model is eq. (14)'s sampled components (letters of "QNBKR") plus extra terms of
:mod:`noisefit.theory` (design.md, "Real sensors are not eq. (14)"):

* ``GaussMarkov(sigma, Tc)`` (IEEE 952 C.1.7), parameters ``GaussMarkov.sigma`` [u] and
  ``GaussMarkov.Tc`` [s];
* ``Sinusoid(A, f0)`` (IEEE 952 C.1.6, random phase), ``Sinusoid.A`` [u], ``Sinusoid.f0`` [Hz];
* the sensor's filter on the white (N) part: ``LowPass(a)``, parameter ``LowPass.a`` (1), or
  ``MovingAverage(L)`` with L given (an integer, not sampled, L <= 16);
* clock flicker PM ``FlickerPM(h1, f_h)``, parameter ``FlickerPM.h1`` [u^2 s^2] (s^2 for
  fractional frequency), its bandwidth f_h fixed at the Nyquist frequency ``1/(2 dt)`` (the
  tensor's column needs it: :mod:`noisefit.avar_flicker_pm`); at most one.

Every parameter is sampled as its log10 and named in results by these dotted names
(``Posterior.names``, ``samples``, ``summary``, ``to_frame``, results.json); a second term of
a kind is keyed ``GaussMarkov_2``, ``Sinusoid_2``. :class:`AvarModel` holds the choices (sizes
and kinds, dynamax's static configuration); the parameter values are the likelihood's argument.
"""

from __future__ import annotations

import dataclasses

from noisefit import theory
from noisefit import units as _units

__all__ = ["AvarModel", "EXTRA_PARAMS", "MA_MAX_L", "GM_PEAK", "SIN_PEAK", "GM_PEAK_TC",
           "SIN_PEAK_F0TAU", "param_unit"]

EXTRA_PARAMS = {"GaussMarkov": ("sigma", "Tc"), "Sinusoid": ("A", "f0"), "LowPass": ("a",),
                "MovingAverage": (), "FlickerPM": ("h1",)}
"""The sampled parameters of each extra term (MovingAverage's L is given, not sampled)."""

MA_MAX_L = 16        # the largest MovingAverage L (its correction within the exact lags)
GM_PEAK = 0.381      # max over tau of the GM AVAR / sigma^2 (at tau = 1.89 Tc)
SIN_PEAK = 0.525     # max of sin^4(x)/x^2 (x = 1.166)
GM_PEAK_TC = 1.89    # the GM AVAR peaks at tau = GM_PEAK_TC Tc (IEEE 952 C.1.7)
SIN_PEAK_F0TAU = 0.371  # the sinusoid AVAR peaks at f0 tau = 0.371 (= 1.166 / pi, C.1.6)


def param_unit(name: str, units: str | None) -> str:
    """Unit of a dotted extra parameter (``u`` replaced by the data's rate units):
    :func:`noisefit.units.param_unit`."""
    return _units.param_unit(name, units or "u")


def _as_term(t, dt):
    """A theory term from `t` (a kind name, at its default start shape for sample interval
    `dt` s, or a theory term, checked)."""
    if isinstance(t, str):
        if t == "GaussMarkov":
            return theory.GaussMarkov(1.0, 10 * dt)
        if t == "Sinusoid":
            return theory.Sinusoid(1.0, 0.1 / dt)
        if t == "LowPass":
            return theory.LowPass(0.5)
        if t == "MovingAverage":
            return theory.MovingAverage(2)   # L chosen by the start's grid (2..16)
        if t == "FlickerPM":
            return theory.FlickerPM(1.0, f_h=0.5 / dt)
        raise ValueError(f"extra term {t!r}: use 'GaussMarkov', 'Sinusoid', 'LowPass', "
                         "'FlickerPM' or a theory term such as theory.MovingAverage(4)")
    (t,) = theory.check_extra((t,))
    if isinstance(t, theory.FlickerPM):
        from noisefit.avar_flicker_pm import check_nyquist_fh

        f_h = 0.5 / dt if t.f_h is None else check_nyquist_fh(t.f_h, dt)
        return theory.FlickerPM(t.h1, f_h=f_h)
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
        if sum(isinstance(t, theory.FlickerPM) for t in terms) > 1:
            raise ValueError("extra holds more than one FlickerPM term; give one (its h1)")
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
            out.append(t if not kw else dataclasses.replace(t, **{f: float(v) for f, v in kw.items()}))
        return tuple(out)

    def with_terms(self, terms) -> AvarModel:
        return AvarModel(self.components, tuple(terms))

