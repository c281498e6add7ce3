"""Figures and the ``fleet.html`` page of a population fit (:mod:`noisefit.population`): each
unit's interval as a strip, the population bands, the claim verdicts."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from noisefit._files import atomic_write_text
from noisefit.population import SIGMA_SCALE, PopulationFit, parse_population_claim

__all__ = ["strip_plot", "write_html"]


def _png(fig) -> str:
    import base64
    import io

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90, bbox_inches="tight")
    return base64.b64encode(buf.getvalue()).decode()


def strip_plot(pfit: PopulationFit, name: str, ax=None, claims=None):
    """Each unit's 90% interval (grey: alone, black: pooled) in datasheet units, the population
    median's interval (blue band) and the max_quantile's interval (orange band), claim bounds."""
    import matplotlib.pyplot as plt

    quantity, factor, dunit = pfit._datasheet(name)
    if ax is None:
        _, ax = plt.subplots(figsize=(6, 0.25 * len(pfit.units) + 1.5))
    sh = pfit.shrunken()
    sh = sh[sh["param"] == name].reset_index(drop=True)
    pf = pfit.params[name]
    a = (1 - pfit.interval) / 2
    for q, color, label in ((0.5, "tab:blue", "population median"),
                            (pfit.max_quantile, "tab:orange", f"population q{100 * pfit.max_quantile:g}")):
        lo, hi = np.quantile(10.0 ** pf.quantile_draws(q) * factor, [a, 1 - a])
        ax.axvspan(lo, hi, color=color, alpha=0.25, label=f"{label} ({pfit.interval:.0%})")
    yy = np.arange(len(sh))
    ax.hlines(yy + 0.15, sh["lo"] * factor, sh["hi"] * factor, color="0.6", lw=2, label="unit alone")
    ax.hlines(yy - 0.15, sh["pooled_lo"] * factor, sh["pooled_hi"] * factor, color="k", lw=2, label="pooled")
    ax.plot(sh["pooled_median"] * factor, yy - 0.15, "k|")
    for c in claims or []:
        ax.axvline(c.value, color="tab:red", ls="--", lw=1)
    ax.set_yticks(yy, [f"{u} {c}" for u, c in zip(sh["unit"], sh["channel"])], fontsize=7)
    ax.set_xscale("log")
    ax.set_xlabel(f"{quantity} [{dunit}]")
    ax.legend(fontsize=7, loc="best")
    return ax


def write_html(path, fits, claims=None, fleet_result=None) -> None:
    """``fleet.html``: per group and parameter the strip plot, the population table and the
    claim verdicts (a DataFrame from :meth:`PopulationFit.check`, with a ``group`` column)."""
    import html

    import matplotlib.pyplot as plt

    from noisefit.datasheet import parse_claim

    if isinstance(fits, PopulationFit):
        fits = {"all": fits}
    parts = ["<html><head><meta charset='utf-8'><title>noisefit fleet</title><style>"
             "body{font-family:sans-serif;max-width:1100px;margin:auto} table{border-collapse:collapse;"
             "font-size:12px} td,th{border:1px solid #ccc;padding:2px 6px}</style></head><body>",
             "<h1>noisefit fleet report</h1>"]
    if fleet_result is not None:
        t = fleet_result.table
        parts.append(f"<p>{len(t)} tasks, {int((t['status'] == 'ok').sum())} ok, "
                     f"{int((t['status'] != 'ok').sum())} failed; "
                     f"{html.escape(str(fleet_result.timing.get('executor', '')))}"
                     f", {fleet_result.timing.get('wall_s', float('nan')):.1f} s.</p>")
        bad = t[t["status"] != "ok"]
        if len(bad):
            parts.append("<h2>Failed tasks</h2>" + bad[["key", "error"]].to_html(index=False))
    parts.append("<p>Model: log10 of each parameter ~ Normal(mu, sigma) across the units of a group; "
                 f"mu flat, sigma half-Cauchy({SIGMA_SCALE} decade); each unit's draws reweighted by the "
                 "population density over its own prior. Bias instability read as the ADEV floor "
                 "(0.664 B) unless stated.</p>")
    if claims is not None and len(claims):
        parts.append("<h2>Claim verdicts</h2>"
                     + claims.to_html(index=False, float_format=lambda v: f"{v:.4g}"))
    for g, pfit in fits.items():
        parts.append(f"<h2>Group {html.escape(str(g))} ({len(pfit.units)} units, {pfit.rate_units})</h2>")
        parts.append(pfit.summary().to_html(index=False, float_format=lambda v: f"{v:.4g}"))
        for name in pfit.params:
            cl = []
            if claims is not None and len(claims):
                sub = claims[claims.get("group", g) == g] if "group" in claims else claims
                for text in sub["claim"]:
                    pc = parse_population_claim(text)
                    c = parse_claim(pc.quantity, pc.text, pfit.rate_units)
                    if pfit._datasheet(name)[0] == c.quantity:
                        cl.append(c)
            fig, ax = plt.subplots(figsize=(7, 0.22 * len(pfit.units) + 1.8))
            strip_plot(pfit, name, ax=ax, claims=cl)
            ax.set_title(f"{g}: {name}", fontsize=9)
            parts.append(f"<img src='data:image/png;base64,{_png(fig)}'>")
            plt.close(fig)
    parts.append("</body></html>")
    atomic_write_text(Path(path), "\n".join(parts))
