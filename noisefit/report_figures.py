"""The figures of a report (:func:`noisefit.report.write_report`): the Allan deviation with
every result and the truth, the terms of eq. (14) under one result, the sigma-tau plot of the
Stable32 deviations (68.3% intervals; the model ADEV of eq. (14) and the exact MDEV of
:func:`noisefit.clock.mdev`), and the corner plot of each posterior; PNG files written
atomically (:mod:`noisefit._files`). matplotlib is imported when a figure is drawn.
"""

from __future__ import annotations

import io as _io
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from noisefit._files import atomic_write_bytes
from noisefit.results import is_posterior

if TYPE_CHECKING:
    from noisefit.report import ChannelReport

__all__ = ["adev_figure", "deviations_figure", "corner_figure", "save_png", "close_figure"]


def _figure(width=7.5, height=5.0):
    from matplotlib.figure import Figure

    return Figure(figsize=(width, height), dpi=100, layout="constrained")


def save_png(fig, path: Path) -> bytes:
    """Write `fig` as a PNG to `path` (atomically) and return its bytes (for the HTML page)."""
    buf = _io.BytesIO()
    fig.savefig(buf, format="png")
    data = buf.getvalue()
    atomic_write_bytes(path, data)
    return data


def _as_figure(obj):
    """The Figure behind whatever a plotting function returned (Figure, Axes, array, tuple)."""
    from matplotlib.figure import Figure

    if isinstance(obj, Figure):
        return obj
    if isinstance(obj, tuple) and obj and isinstance(obj[0], Figure):
        return obj[0]
    if hasattr(obj, "figure"):
        return obj.figure
    arr = np.asarray(obj, dtype=object).ravel()
    if arr.size and hasattr(arr[0], "figure"):
        return arr[0].figure
    raise TypeError(f"cannot find the figure of {type(obj).__name__}")


def close_figure(fig) -> None:
    """Close `fig` in pyplot where pyplot holds it (figures made by plot.corner do)."""
    import matplotlib.pyplot as plt

    if plt.fignum_exists(getattr(fig, "number", -1)):
        plt.close(fig)


def adev_figure(ch: ChannelReport, results, *, components: bool, title: str):
    """The channel's Allan deviation with `results` (:func:`noisefit.plot.adev`) and the truth
    dotted where known; with `components` the y axis stops 30 times below the smallest ADEV."""
    from noisefit import plot

    fig = _figure(9.5, 5.5)
    ax = fig.subplots()
    plot.adev(ch.av, *results, ax=ax, components=components)
    if ch.truth is not None:
        from noisefit import theory

        tau = np.asarray(ch.av.tau)
        ax.plot(tau, np.sqrt(np.asarray(theory.avar(ch.truth.filled(), tau, dt=ch.av.dt))), "k:", lw=1.5,
                label="truth")
    if components:  # the small terms would stretch the axis over many decades
        adev = np.asarray(ch.av.adev, dtype=float)
        ax.set_ylim(bottom=float(np.nanmin(adev[adev > 0])) / 30)
    ax.legend(fontsize="x-small", loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0)
    ax.set_title(title)
    return fig


def deviations_figure(ch: ChannelReport, result):
    """Sigma-tau plot: every deviation of the channel with its 68.3% interval (TDEV, in s, on
    its own axis) and, for ADEV and MDEV, the exact curves of the main result's model."""
    from noisefit import clock, theory

    frac = [d for d in ch.deviations if d.kind != "tdev"]
    tdev = [d for d in ch.deviations if d.kind == "tdev"]
    fig = _figure(9.5 if tdev else 7.5, 4.8)
    axes = fig.subplots(1, 2 if tdev else 1, squeeze=False)[0]
    for ax, group in zip(axes, (frac, tdev) if tdev else (frac,)):
        for d in group:
            lo, hi = d.ci()
            line = ax.errorbar(d.tau, d.dev, yerr=[d.dev - lo, hi - d.dev], fmt="o-", ms=3,
                               lw=1, capsize=2, label=d.kind)
            params = getattr(result, "params", None)
            if params is not None and d.kind in ("adev", "mdev"):
                p = params.filled() if hasattr(params, "filled") else params
                if d.kind == "adev":
                    model = np.sqrt(np.asarray(theory.avar(p, d.tau, dt=d.tau0)))
                else:
                    model = clock.mdev(p, d.tau, dt=d.tau0)
                ax.plot(d.tau, model, "--", color=line[0].get_color(), lw=1,
                        label=f"{d.kind} model ({result.method})")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("tau [s]")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize="x-small")
    unit = "fractional frequency" if ch.units in (None, "1") else ch.units
    axes[0].set_ylabel(f"sigma(tau) [{unit}]")
    if tdev:
        axes[1].set_ylabel("TDEV [s]" if ch.units in (None, "1") else f"TDEV [{ch.units} s]")
    fig.suptitle(f"{ch.name}: stability (68.3% intervals)")
    return fig


class _Truth:
    """The truth as a point for plot.corner (labelled "truth")."""

    method = "truth"

    def __init__(self, params):
        self.params = params


def corner_figure(post, ch: ChannelReport):
    """plot.corner of the posterior `post` with the truth and the channel's point estimates."""
    from noisefit import plot

    points = [r for r in ch.results if r is not post and not is_posterior(r)]
    if ch.truth is not None:
        points = [_Truth(ch.truth), *points]
    return _as_figure(plot.corner(post, *points))
