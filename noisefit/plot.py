"""Figures: the Allan deviation with every result on it, and corner plots of posteriors.

matplotlib is imported when a function is called, not with the module. Results are read
through the result protocol (:class:`noisefit.results.Result`: ``params``, ``method``,
``units``, ``diagnostics.lines`` of a slope reading, ``predictive``), so every result type
works.
"""

from __future__ import annotations

import math

import numpy as np

from noisefit import units as _units
from noisefit.params import NAMES, NoiseParams
from noisefit.results import Result, is_posterior, misfit_taus

__all__ = ["adev", "corner"]

_BAND_LEVELS = (0.05, 0.5, 0.95)
_DASHES = {"Q": (1, 1.5), "N": (4, 2), "B": (6, 2, 1, 2), "K": (2, 2), "R": (8, 2, 2, 2)}
_MISFIT_MARKERS = ("x", "+", "1", "2", "3", "4")   # one per result: flags on one tau stay apart


def adev(av, *results, ax=None, components: bool = True, level: float = 0.683):
    """Log-log Allan deviation of `av` with its confidence intervals and each result's model.

    Parameters
    ----------
    av : AllanVariance
        One channel (``av.channel(i)``); ADEV in ``av.units``, tau in s.
    *results : Estimate, Posterior, ...
        Drawn on the same axes, one colour each:

        - the model ADEV ``sqrt(theory.avar(params, tau))`` (eq. (14)), label ``"<method> model"``;
        - with ``components=True`` each non-zero term dashed, label ``"<method> <name>"``;
        - a slope reading's fixed-slope lines over the taus used, ``"<method> slope <name>"``,
          and the read-off points (Q at sqrt(3) s, N at 1 s, K at 3 s, R at sqrt(2) s; the
          floor 0.664 B), ``"<method> read <name>"``;
        - a posterior (``samples`` and a ``predictive``): the 90% band of the model ADEV,
          ``"<method> 90% band"``, its median, ``"<method> median"``, and the 90% band of a
          replicated empirical ADEV, ``"<method> replicated 90%"``, at the observed taus;
        - a result with a ``predictive``: the taus its check flags as misfit, crossed in the
          result's colour with a marker of its own (x, +, then tri-marks), so that two
          methods' flags on one tau stay apart, ``"<method> misfit"``.
    ax : matplotlib Axes, optional
        Drawn into; a new figure otherwise.
    components : bool
        Draw the per-component curves.
    level : float
        Confidence level of the data's error bars (chi-square with the edf, ``av.ci``).

    Returns
    -------
    matplotlib.axes.Axes
    """
    import matplotlib.pyplot as plt

    av = _check_av(av)
    for k, r in enumerate(results):
        if not isinstance(r, Result):
            raise TypeError(f"plot.adev: result {k} ({type(r).__name__}) is not a noisefit "
                            "result; pass the outputs of slope_fit, lsq_fit or a posterior")
    if ax is None:
        _, ax = plt.subplots(figsize=(7, 5))
    lo, hi = av.ci(level)
    dev = av.adev
    ax.errorbar(av.tau, dev, yerr=[dev - lo, hi - dev], fmt="o", ms=4, color="k", capsize=2,
                label=f"ADEV ({100 * level:.3g}% CI)", zorder=5)
    grid = np.geomspace(av.tau[0], av.tau[-1], 200)
    colors = plt.rcParams["axes.prop_cycle"].by_key().get("color", ["C0"])
    for k, r in enumerate(results):
        _draw_result(ax, av, r, grid, colors[k % len(colors)], components,
                     _MISFIT_MARKERS[k % len(_MISFIT_MARKERS)])
    units = av.units or _first_units(results)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel(r"averaging time $\tau$ [s]")
    ax.set_ylabel(f"Allan deviation [{units}]" if units else "Allan deviation [rate units]")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize="small", ncol=1 + (len(results) > 1))
    return ax


def _draw_result(ax, av, r, grid, color, components, marker="x"):
    from noisefit import theory

    method = str(r.method)
    params = r.params.filled()
    if is_posterior(r) and r.predictive is not None:
        pa = r.predictive.band(av.tau, levels=_BAND_LEVELS)
        model = np.sqrt(np.asarray(pa.model))
        rep = np.sqrt(np.asarray(pa.replicated))
        ax.fill_between(av.tau, rep[0], rep[-1], color=color, alpha=0.12, lw=0,
                        label=f"{method} replicated 90%")
        ax.fill_between(av.tau, model[0], model[-1], color=color, alpha=0.35, lw=0,
                        label=f"{method} 90% band")
        ax.plot(av.tau, model[1], color=color, lw=1.5, label=f"{method} median")
    else:
        ax.plot(grid, np.sqrt(np.asarray(theory.avar(params, grid))), color=color, lw=1.5,
                label=f"{method} model")
    if components:
        comp = theory.component_avar(params, grid)
        for name in NAMES:
            if float(getattr(params, name)) > 0:
                ax.plot(grid, np.sqrt(np.asarray(comp[name])), color=color, lw=1,
                        dashes=_DASHES[name], alpha=0.8, label=f"{method} {name}")
    for name, line in (getattr(r.diagnostics, "lines", None) or {}).items():
        _draw_slope_line(ax, method, name, line, color)
    taus = misfit_taus(r)
    if taus.size:
        ys = np.exp(np.interp(np.log(taus), np.log(av.tau), np.log(av.adev)))
        ax.plot(taus, ys, marker, ls="none", ms=12, mew=2.5, color=color, zorder=6,
                label=f"{method} misfit")


def _draw_slope_line(ax, method, name, line, color):
    p, c = line["slope"], line["log10_intercept"]
    taus = np.asarray(line["tau"], dtype=float)
    t0 = line.get("read_tau")
    span = [taus.min(), taus.max()]
    if t0 is not None:
        span = [min(span[0], t0), max(span[1], t0)]
    t = np.geomspace(span[0] / 1.5, span[1] * 1.5, 20)
    ax.plot(t, 10.0 ** (c + p * np.log10(t)), color=color, lw=2.5, alpha=0.45, ls=":",
            label=f"{method} slope {name}")
    if t0 is None:  # B: the floor is read over the region
        t0 = float(np.sqrt(taus.min() * taus.max()))
    ax.plot([t0], [10.0 ** (c + p * math.log10(t0))], marker="D", ms=7, mfc="white", color=color,
            ls="none", zorder=7, label=f"{method} read {name}")


def corner(posterior, *points, labels=None, names=None, bins: int = 30, fig=None):
    """Corner plot of the log10 parameters of a posterior, with point estimates marked.

    Parameters
    ----------
    posterior : Posterior (or anything with ``.samples``: dict name -> array of draws)
        Draws in rate units; components fixed at zero (all draws 0) are left out.
    *points : Estimate, NoiseParams or dict name -> value
        Marked on every panel (e.g. slope_fit and lsq_fit results); a ``None`` or zero value
        is not drawn. Labelled by their ``.method`` where they have one, else "point k".
    labels : sequence of str, optional
        Legend labels of `points` (one per point), e.g. ``labels=["truth"]`` for a
        NoiseParams of the simulation truth.
    names : sequence of str, optional
        Parameters to show (default: every one with positive draws, in Q N B K R order).
    bins : int
        Histogram bins.
    fig : matplotlib Figure, optional
        Drawn into (it must be empty); a new one otherwise.

    Returns
    -------
    matplotlib.figure.Figure with a d x d grid of axes (``fig.axes``): histograms of
    ``log10(parameter)`` on the diagonal, 2-D histograms below it; an upper limit
    (``posterior.upper_limits``) is marked in its axis label.
    """
    import matplotlib.pyplot as plt

    names, logs = _log_draws(posterior, names)
    marks = _marks(points, labels)
    d = len(names)
    if fig is None:
        fig = plt.figure(figsize=(2.3 * d + 0.6, 2.3 * d + 0.6))
    axes = fig.subplots(d, d, squeeze=False)
    units = getattr(posterior, "units", None)
    upper = getattr(posterior, "upper_limits", None) or {}
    colors = plt.rcParams["axes.prop_cycle"].by_key().get("color", ["C0"])
    for i, ni in enumerate(names):
        for j, nj in enumerate(names):
            ax = axes[i, j]
            if j > i:
                ax.set_axis_off()
                continue
            _draw_panel(ax, logs[ni], logs[nj], ni, nj, i == j, marks, colors, bins)
            if i == d - 1:
                ax.set_xlabel(_axis_label(nj, units, upper))
            else:
                ax.set_xticklabels([])
            if j == 0 and i > 0:
                ax.set_ylabel(_axis_label(ni, units, upper))
    for j in range(d):  # one x range per column
        _share_limits([axes[i, j] for i in range(j, d)], "x")
    for i in range(1, d):  # one y range per row, off the diagonal
        _share_limits([axes[i, j] for j in range(i)], "y")
    if marks:
        _points_legend(fig)
    title = getattr(posterior, "method", None)
    if title:
        fig.suptitle(str(title))
    return fig


def _log_draws(posterior, names) -> tuple[list[str], dict]:
    """The parameters to show (`names`, or every one with positive draws in Q N B K R order)
    and ``{name: log10 of its positive draws}``."""
    samples = getattr(posterior, "samples", None)
    if not isinstance(samples, dict):
        raise TypeError(f"plot.corner: posterior must have .samples (dict name -> draws), not "
                        f"{type(posterior).__name__}")
    if names is None:
        names = [n for n in NAMES if n in samples and np.any(np.asarray(samples[n]) > 0)]
    else:
        names = list(names)
        bad = [n for n in names if n not in samples]
        if bad:
            raise ValueError(f"plot.corner: names {bad} are not in the posterior's samples "
                             f"{sorted(samples)}")
    if not names:
        raise ValueError("plot.corner: the posterior has no parameter with positive draws")
    logs = {}
    for n in names:
        s = np.asarray(samples[n], dtype=float).ravel()
        s = s[s > 0]
        if s.size == 0:
            raise ValueError(f"plot.corner: parameter {n} has no positive draws; leave it out "
                             "with names=")
        logs[n] = np.log10(s)
    return names, logs


def _marks(points, labels) -> list[tuple[str, dict]]:
    """``(label, {name: log10 value})`` of each point, labelled by `labels` when given."""
    marks = [_point_values(pt, k) for k, pt in enumerate(points)]
    if labels is not None:
        labels = [str(lbl) for lbl in labels]
        if len(labels) != len(points):
            raise ValueError(f"plot.corner: labels has {len(labels)} entries for {len(points)} "
                             "points; give one label per point")
        marks = [(lbl, vals) for lbl, (_, vals) in zip(labels, marks)]
    return marks


def _draw_panel(ax, yi_logs, xj_logs, ni: str, nj: str, diagonal: bool, marks, colors, bins: int) -> None:
    """One panel at or below the diagonal: the histogram of log10 `ni` (diagonal) or the 2-D
    histogram of (`nj`, `ni`), and each point as a line (diagonal) or a square."""
    if diagonal:
        ax.hist(yi_logs, bins=bins, color="0.4", histtype="stepfilled", alpha=0.6)
        ax.set_yticks([])
    else:
        m = min(yi_logs.size, xj_logs.size)
        ax.hist2d(xj_logs[:m], yi_logs[:m], bins=bins, cmap="Greys")
    for k, (label, vals) in enumerate(marks):
        color = colors[(k + 1) % len(colors)]
        xj = vals.get(nj)
        yi = vals.get(ni)
        if diagonal and xj is not None:
            ax.axvline(xj, color=color, lw=1.5, label=label)
        elif not diagonal and xj is not None and yi is not None:
            ax.plot([xj], [yi], marker="s", ms=6, color=color, ls="none", label=label)


def _points_legend(fig) -> None:
    """One legend entry per point, whichever panels it appears in."""
    seen = {}
    for ax in fig.axes:
        for h, lbl in zip(*ax.get_legend_handles_labels()):
            seen.setdefault(lbl, h)
    fig.legend(list(seen.values()), list(seen), loc="upper right", fontsize="small")


def _share_limits(axes, which) -> None:
    if not axes:
        return
    get = "get_xlim" if which == "x" else "get_ylim"
    lims = np.array([getattr(ax, get)() for ax in axes])
    lo, hi = lims[:, 0].min(), lims[:, 1].max()
    for ax in axes:
        (ax.set_xlim if which == "x" else ax.set_ylim)(lo, hi)


def _axis_label(name, units, upper) -> str:
    unit = _units.param_unit(name, units) if units else "rate units"
    text = f"log10 {name} [{unit}]"
    if upper.get(name, False):
        text += " (upper limit)"
    return text


def _point_values(pt, k) -> tuple[str, dict]:
    """(label, {name: log10 value}) of a point; None / 0 values are left out."""
    label = getattr(pt, "method", None) or f"point {k + 1}"
    if isinstance(pt, NoiseParams):
        vals = pt.as_dict()
    elif isinstance(pt, dict):
        vals = pt
    elif hasattr(pt, "params") and isinstance(pt.params, NoiseParams):
        vals = pt.params.as_dict()
    else:
        raise TypeError(f"plot.corner: point {k} must be an Estimate, a NoiseParams or a dict, not "
                        f"{type(pt).__name__}")
    out = {}
    for n, v in vals.items():
        if v is not None and float(v) > 0:
            out[n] = math.log10(float(v))
    return str(label), out


def _first_units(results):
    for r in results:
        u = getattr(r, "units", None)
        if u:
            return u
    return None


def _check_av(av):
    from noisefit.avar import AllanVariance

    if not isinstance(av, AllanVariance):
        raise TypeError(f"plot.adev: av must be a noisefit.AllanVariance, not {type(av).__name__}")
    if av.avar.ndim != 1:
        raise ValueError(f"plot.adev: av has {av.n_channels} channels; plot one with av.channel(i)")
    return av
