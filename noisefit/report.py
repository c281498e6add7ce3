"""Reports: a self-contained ``report.html`` with its figures as PNG files beside it, and
``results.json`` (and a Kalibr ``imu.yaml`` where the data have gyro or accelerometer units).

One section per channel: the Allan deviation plot with every result (``noisefit.plot.adev``),
the comparison table in datasheet units (ARW deg/sqrt(h), bias instability as the ADEV floor
``0.664 B``, RRW deg/h/sqrt(h), VRW m/s/sqrt(h), ...) with the truth beside it where known,
the same in rate units, the datasheet verdicts, the corner plot of each posterior and the
sampler diagnostics.

The text tables are also used by the command line (:func:`datasheet_table`). The figures
are drawn in :mod:`noisefit.report_figures`.
"""

from __future__ import annotations

import base64
import dataclasses
import html
import math
import re
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from noisefit import units as _units
from noisefit._files import atomic_write_text
from noisefit.datasheet import kalibr_yaml, write_results_json
from noisefit.params import LONG_NAMES, NAMES
from noisefit.quantities import BI_FACTOR, datasheet_factor, default_unit, has_datasheet, quantities_for
from noisefit.report_figures import adev_figure, close_figure, corner_figure, deviations_figure, save_png
from noisefit.results import format_value, is_posterior, misfit_taus

__all__ = ["ChannelReport", "datasheet_table", "has_datasheet_units", "rate_table", "table_footnote",
           "write_report"]


def has_datasheet_units(units) -> bool:
    """True for gyro or accelerometer rate units (those with datasheet quantities); False for
    None and for clock data (fractional frequency "1"). :func:`noisefit.quantities.has_datasheet`."""
    return has_datasheet(units)


@dataclasses.dataclass(frozen=True, eq=False)
class ChannelReport:
    """What the report shows for one channel.

    Attributes:
        name: channel label (a column name, ``"gyro"`` for the demo).
        av: the channel's :class:`~noisefit.avar.AllanVariance`.
        results: estimates and posteriors for this channel (duck-typed results).
        truth: NoiseParams used to simulate the data, if known.
        checks: :func:`noisefit.check_datasheet` tables of this channel (one per result).
        notes: free text lines shown under the section title.
        deviations: :class:`noisefit.deviations.Deviation` curves shown as Stable32 tables
            (tau, N, alpha, sigma, min, max at 68.3%) and written into results.json.
        outliers: ``(Outliers, masked)`` from :func:`noisefit.outliers.detect_outliers` and
            whether the flagged samples were masked (NaN gaps), or None.
    """

    name: str
    av: object
    results: tuple = ()
    truth: object = None
    checks: tuple = ()
    notes: tuple = ()
    deviations: tuple = ()
    outliers: object = None

    @property
    def units(self) -> str | None:
        return getattr(self.av, "units", None)


#: The five terms as a clock's noise types, for fractional-frequency data (units "1"; the
#: correspondence of :data:`noisefit.clock.H_TABLE`).
CLOCK_NAMES = {"Q": "white PM", "N": "white FM", "B": "flicker FM", "K": "random-walk FM",
               "R": "frequency drift"}

#: Ends a table cell whose parameter the result cannot vouch for (:data:`NOT_ASSESSABLE_NOTE`).
NOT_ASSESSABLE_MARK = " (!)"
NOT_ASSESSABLE_NOTE = ("(!) not assessable: the method's own predictive check fails at the taus "
                       "that decide this term (or another term explains them as well), so its "
                       "value and interval are not to be trusted; the notes name the taus")


def _cell(value, interval, upper: bool, factor: float) -> str:
    """A table cell: the value to 4 digits, its interval or bound to 3, times `factor`."""
    v = None if value is None else float(value) * factor
    lo, hi = (None, None) if interval is None else (float(x) * factor for x in interval)
    return format_value(v, lo, hi, None, upper, digits=4, bound_digits=3)


def _result_cell(result, name: str, factor: float) -> str:
    """The cell of parameter `name` of `result`, marked where it is not assessable
    (:func:`noisefit.avar_model.assessability`, as in ``compare()`` and the claim verdicts)."""
    from noisefit.avar_model import assessability

    cell = _cell(getattr(result.params, name), (result.intervals or {}).get(name),
                 bool((result.upper_limits or {}).get(name)), factor)
    return cell if assessability(result, name)[0] else cell + NOT_ASSESSABLE_MARK


def table_footnote(frame) -> str | None:
    """:data:`NOT_ASSESSABLE_NOTE` where a cell of `frame` (from :func:`datasheet_table` or
    :func:`rate_table`) carries the mark, else None."""
    marked = any(str(v).endswith(NOT_ASSESSABLE_MARK) for v in frame.to_numpy().ravel())
    return NOT_ASSESSABLE_NOTE if marked else None


def _label(result, i: int, taken: set) -> str:
    label = str(result.method)
    while label in taken:
        label += "'"
    taken.add(label)
    return label


def datasheet_table(results: Sequence, *, truth=None, units: str | None = None,
                    bias_convention: str = "adev_floor"):
    """Results side by side in datasheet units (a DataFrame of text cells).

    Rows: quantization, arw (vrw), noise_density, bias_instability, rrw, rate_ramp; columns:
    unit, truth (if given), then one per result with ``value [lo, hi]`` (the result's own
    interval: 90% for posteriors, the estimate's level for classic fits) or ``< hi`` for a
    parameter the data bound only from above; a cell ends in :data:`NOT_ASSESSABLE_MARK` where
    the result's predictive check fails at the taus that decide the term
    (:func:`table_footnote` gives the line that explains it).
    """
    import pandas as pd

    units = units or next((r.units for r in results if r.units), None)
    if units is None:
        raise ValueError("datasheet_table needs rate units (the results have units=None)")
    rows = []
    for quantity in quantities_for(units):
        name, factor = datasheet_factor(quantity, units, bias_convention=bias_convention)
        unit = default_unit(quantity, units)
        row = {"quantity": quantity, "unit": unit + (" (ADEV floor)" if name == "B"
                                                     and bias_convention == "adev_floor" else "")}
        if truth is not None:
            row["truth"] = _cell(getattr(truth, name), None, False, factor)
        taken: set = set()
        for i, r in enumerate(results):
            row[_label(r, i, taken)] = _result_cell(r, name, factor)
        rows.append(row)
    return pd.DataFrame(rows).set_index("quantity")


def rate_table(results: Sequence, *, truth=None, units: str | None = None):
    """Results side by side in the data's rate units (Q u s, N u s^1/2, B u, K u s^-1/2, R u s^-1),
    marked as in :func:`datasheet_table`; for fractional-frequency data (units "1") the rows
    carry the clock's names of the terms (:data:`CLOCK_NAMES`)."""
    import pandas as pd

    units = units or next((r.units for r in results if r.units), None)
    long_names = CLOCK_NAMES if units == "1" else LONG_NAMES
    rows = []
    for name in NAMES:
        row = {"parameter": f"{name} ({long_names[name]})",
               "unit": _units.param_unit(name, units) if units else "-"}
        if truth is not None:
            row["truth"] = _cell(getattr(truth, name), None, False, 1.0)
        taken: set = set()
        for i, r in enumerate(results):
            row[_label(r, i, taken)] = _result_cell(r, name, 1.0)
        rows.append(row)
    return pd.DataFrame(rows).set_index("parameter")


# ----------------------------------------------------------------------------------------------
# HTML

_CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Roboto,sans-serif;max-width:72em;margin:2em auto;
padding:0 1em;color:#222;line-height:1.4}
table{border-collapse:collapse;margin:.6em 0 1.2em;font-size:.9em}
th,td{border:1px solid #ccc;padding:.25em .6em;text-align:right}
th:first-child,td:first-child{text-align:left}
thead th{background:#f2f2f2}
td.consistent{background:#e3f5e1} td.inconsistent{background:#fbe0e0} td.undecided{background:#fdf5d8}
img{max-width:100%;height:auto;border:1px solid #eee}
code,pre{background:#f6f6f6;padding:.1em .3em}
.note{color:#555;font-size:.9em}
"""


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", text).strip("_") or "channel"


def _html_table(frame, *, verdicts: bool = False) -> str:
    cols = list(frame.columns)
    head = "".join(f"<th>{html.escape(str(c))}</th>" for c in [frame.index.name or "", *cols])
    body = []
    for idx, row in frame.iterrows():
        cells = [f"<td>{html.escape(str(idx))}</td>"]
        for c in cols:
            v = row[c]
            if isinstance(v, float):
                text = "" if math.isnan(v) else f"{v:.4g}"
            else:
                text = str(v)
            cls = f' class="{html.escape(text)}"' if verdicts and c == "verdict" else ""
            cells.append(f"<td{cls}>{html.escape(text)}</td>")
        body.append("<tr>" + "".join(cells) + "</tr>")
    return f"<table><thead><tr>{head}</tr></thead><tbody>{''.join(body)}</tbody></table>"


def _img(data: bytes, name: str, alt: str) -> str:
    b64 = base64.b64encode(data).decode("ascii")
    return (f'<figure><img src="data:image/png;base64,{b64}" alt="{html.escape(alt)}">'
            f'<figcaption class="note">{html.escape(name)}</figcaption></figure>')


def _diagnostics_html(result) -> str:
    """The result's diagnostics (a NamedTuple, nested ones flattened), its summary table and
    its predictive check."""
    rows = []
    for head in ("diagnostics", "fit"):
        diag = getattr(result, head, None)
        items = diag._asdict().items() if hasattr(diag, "_asdict") else []
        for k, v in items:
            if hasattr(v, "_asdict"):
                v = ", ".join(f"{a}={_short(b)}" for a, b in v._asdict().items())
            rows.append(f"<tr><td>{html.escape(f'{head}.{k}')}</td>"
                        f"<td>{html.escape(_short(v))}</td></tr>")
    parts = [f"<table><tbody>{''.join(rows)}</tbody></table>"] if rows else []
    if is_posterior(result):
        parts.append(_html_table(result.summary()))
    if result.predictive is not None:
        n = len(result.predictive.check())
        bad = misfit_taus(result)
        taus = ", ".join(f"{t:g}" for t in bad) if bad.size else "none"
        parts.append(f"<p>Predictive check: {bad.size} of {n} taus flagged as misfit "
                     f"({html.escape(taus)} s).</p>")
    return "".join(parts)


def _short(v) -> str:
    """A table cell for a diagnostic value: numbers to 4 digits, long arrays by shape."""
    if isinstance(v, (str, Mapping)) or v is None:
        return str(v)
    if isinstance(v, tuple) and v and isinstance(v[0], tuple) and hasattr(v[0], "_asdict"):
        return "; ".join(" ".join(f"{x:.4g}" if isinstance(x, float) else str(x) for x in s)
                         for s in v)       # e.g. the steps of the model choice
    try:
        arr = np.asarray(v)
    except ValueError:                     # ragged sequences
        return str(v)
    if arr.dtype.kind in "biuf":
        return ", ".join(f"{x:.4g}" for x in np.ravel(arr)) if arr.size <= 20 else f"array {arr.shape}"
    return str(v)


def _results_for_export(results):
    """The result to export per channel: a posterior over a point estimate, one whose model
    passes its predictive check at more taus over one that passes at fewer, a result with a
    predictive over one without, and the later of equals (the CLI lists the Kalman path
    last)."""
    ok = [(k, r) for k, r in enumerate(results)
          if getattr(r.params, "N", None) is not None and getattr(r.params, "K", None) is not None]
    if not ok:
        return None

    def rank(item):
        k, r = item
        return (is_posterior(r), r.predictive is not None, -misfit_taus(r).size, k)

    return max(ok, key=rank)[1]


_DEV_TITLES = {"adev": "overlapping Allan deviation (NIST SP 1065 eq. (11))",
               "mdev": "modified Allan deviation (eq. (14))", "tdev": "time deviation (eq. (15))",
               "hdev": "overlapping Hadamard deviation (eq. (18))",
               "totdev": "total deviation (eq. (25))"}


def stability_frame(d):
    """The Stable32 table of a Deviation with the index ``AF`` (for the HTML table)."""
    frame = d.to_frame()
    frame["AF"] = frame["AF"].astype(str)
    frame["N"] = frame["N"].astype(str)
    frame["alpha"] = frame["alpha"].astype(str)
    return frame.set_index("AF")


def h_table(results: Sequence):
    """Results side by side as the clock's power-law coefficients (a DataFrame of text
    cells): rows h2 (white PM) .. h-2 (random-walk FM) and D (drift), columns unit, then one
    per result with ``value [lo, hi]`` or ``< hi`` (:func:`noisefit.clock.h_frame`, f_h = 1/(2
    tau0); each map is monotone, so the intervals are the mapped ones), marked as in
    :func:`datasheet_table`; ``-`` where the model has no such term (h1 without FlickerPM)."""
    import pandas as pd

    from noisefit.avar_model import assessability
    from noisefit.clock import H_NAMES, H_TABLE, H_UNITS, h_frame

    kinds = {**CLOCK_NAMES, "FlickerPM.h1": "flicker PM"}
    rows = {h: {"coefficient": f"{h} ({kinds[H_TABLE[h][0]]})", "unit": H_UNITS[h]}
            for h in H_NAMES}
    taken: set = set()
    for i, r in enumerate(results):
        label = _label(r, i, taken)
        for h, f in h_frame(r).iterrows():
            if f["imu_parameter"] == "not in model":
                rows[h][label] = "-"
                continue
            iv = None if math.isnan(f["lo"]) else (f["lo"], f["hi"])
            cell = _cell(f["value"], iv, bool(f["upper_limit"]), 1.0)
            rows[h][label] = (cell if assessability(r, f["imu_parameter"])[0]
                              else cell + NOT_ASSESSABLE_MARK)
    return pd.DataFrame(list(rows.values())).set_index("coefficient")


#: The line under :func:`h_table`: the maps from the model's parameters.
H_NOTE = ("S_y(f) = sum h_alpha f^alpha (one-sided, fractional frequency): h0 = 2 N^2, h-1 = "
          "B^2/pi, h-2 = K^2/(2 pi^2), h2 = 4 pi^2 Q^2/f_h with f_h = 1/(2 tau0), D = R, h1 = "
          "FlickerPM.h1 where the model has that term (noisefit.clock)")


def h_section(results) -> str:
    """HTML: the results as the clock's power-law coefficients (:func:`h_table`)."""
    return ("<h3>Power-law coefficients</h3>" + f'<p class="note">{html.escape(H_NOTE)}</p>'
            + "".join(_html_table_with_note(h_table(results))))


def write_report(out_dir, channels: Sequence[ChannelReport], *, title: str = "noisefit report",
                 meta: Mapping | None = None, quantile: float = 0.5, intro: str = "") -> Path:
    """Write ``report.html``, the PNG figures, ``results.json`` and (where it applies) ``imu.yaml``
    into `out_dir` (created if needed). Returns the path of ``report.html``.

    `quantile` is the posterior quantile written into ``imu.yaml`` (0.5 = median). `meta`
    (command line, data file, seed, ...) is shown at the top and stored in ``results.json``.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    body = _header_html(title, intro, meta)
    gyro, accel = [], []
    for ch in channels:
        body.extend(_channel_html(ch, out))
        if has_datasheet_units(ch.units) and ch.results:
            best = _results_for_export(ch.results)
            if best is not None:
                (gyro if _units.rate_kind(ch.units) == "angular" else accel).append(best)
    if gyro or accel:
        body.extend(_kalibr_html(out, gyro, accel, quantile=quantile, rate=1.0 / channels[0].av.dt))
    _write_json(out, channels, meta)
    body.append('<p class="note">Files: results.json (every result), the PNG figures beside this page'
                + (", imu.yaml" if gyro or accel else "") + ".</p>")
    page = (f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>{html.escape(title)}</title>"
            f"<style>{_CSS}</style></head><body>{''.join(body)}</body></html>")
    path = out / "report.html"
    atomic_write_text(path, page)
    return path


def _header_html(title: str, intro: str, meta: Mapping | None) -> list[str]:
    """The page's title, intro, `meta` table and the note on eq. (14) and the intervals."""
    body = [f"<h1>{html.escape(title)}</h1>"]
    if intro:
        body.append(f"<p>{html.escape(intro)}</p>")
    if meta:
        rows = "".join(f"<tr><td>{html.escape(str(k))}</td><td>{html.escape(str(v))}</td></tr>"
                       for k, v in meta.items())
        body.append(f"<table><tbody>{rows}</tbody></table>")
    body.append(f'<p class="note">Parameters of eq. (14): AVAR(tau) = 3Q&sup2;/tau&sup2; + N&sup2;/tau + '
                f"(2 ln2/pi) B&sup2; + K&sup2; tau/3 + R&sup2; tau&sup2;/2. "
                f"Datasheet bias instability is the ADEV floor {BI_FACTOR:.4f}&nbsp;B. Intervals: 90% "
                "central posterior intervals; classic fits at their stated level.</p>")
    return body


def _channel_html(ch: ChannelReport, out: Path) -> list[str]:
    """One channel's section: notes, figures (written into `out`), Stable32 tables, the
    comparison tables, the claims and each posterior's corner plot and diagnostics."""
    slug = _slug(ch.name)
    av = ch.av
    body = [f"<h2>{html.escape(ch.name)}</h2>",
            f'<p class="note">{av.n_samples} samples, dt = {av.dt:g} s '
            f"({av.n_samples * av.dt / 3600:.3g} h), units {html.escape(str(ch.units))}.</p>"]
    for note in ch.notes:
        body.append(f'<p class="note">{html.escape(note)}</p>')
    body.extend(_adev_html(ch, out, slug))
    for d in ch.deviations:
        body.append(f"<h3>{html.escape(d.kind.upper())}: Stable32 table</h3>")
        body.append(f'<p class="note">{html.escape(_DEV_TITLES.get(d.kind, d.kind))}, '
                    f"{d.n_phase} phase points, tau0 = {d.tau0:g} s; sigma in "
                    f"{'s' if d.units == 's' else 'fractional frequency'}; alpha the power-law "
                    "noise type (lag-1 ACF / B1); min and max the 68.3% chi-square interval "
                    "(Greenhall edf).</p>")
        body.append(_html_table(stability_frame(d)))
    body.extend(_comparison_html(ch))
    body.extend(_posteriors_html(ch, out, slug))
    return body


def _adev_html(ch: ChannelReport, out: Path, slug: str) -> list[str]:
    """The Allan deviation with every result, its terms under the exported result, and the
    sigma-tau plot of the deviations, each written as a PNG into `out`."""
    fig = adev_figure(ch, ch.results, components=False, title=f"{ch.name}: Allan deviation and fits")
    body = [_img(save_png(fig, out / f"adev_{slug}.png"), f"adev_{slug}.png", "Allan deviation")]
    main = _results_for_export(ch.results) or (ch.results[-1] if ch.results else None)
    if main is not None:
        fig = adev_figure(ch, [main], components=True,
                           title=f"{ch.name}: the terms of eq. (14), {main.method}")
        name = f"adev_{slug}_components.png"
        body.append(_img(save_png(fig, out / name), name, "Allan deviation by component"))
    if ch.deviations:
        fig = deviations_figure(ch, main)
        name = f"adev_{slug}_deviations.png"
        body.append(_img(save_png(fig, out / name), name, "sigma-tau plot of the deviations"))
        close_figure(fig)
    return body


def _html_table_with_note(frame) -> list[str]:
    note = table_footnote(frame)
    return [_html_table(frame)] + ([f'<p class="note">{html.escape(note)}</p>'] if note else [])


def _comparison_html(ch: ChannelReport) -> list[str]:
    """The results side by side (datasheet and rate units, h-coefficients for clock data) and
    the datasheet claims."""
    import pandas as pd

    body = []
    if ch.results:
        if has_datasheet_units(ch.units):
            body.append("<h3>Comparison in datasheet units</h3>")
            body += _html_table_with_note(datasheet_table(ch.results, truth=ch.truth, units=ch.units))
        body.append("<h3>Comparison in rate units</h3>")
        body += _html_table_with_note(rate_table(ch.results, truth=ch.truth, units=ch.units))
        if ch.units == "1":
            body.append(h_section(ch.results))
    if ch.checks:
        body.append("<h3>Datasheet claims</h3>")
        body.append(_html_table(pd.concat(list(ch.checks)), verdicts=True))
    return body


def _posteriors_html(ch: ChannelReport, out: Path, slug: str) -> list[str]:
    """Each posterior's corner plot (a PNG in `out`) and sampler diagnostics."""
    body = []
    for r in ch.results:
        if not is_posterior(r):
            continue
        method = str(r.method)
        body.append(f"<h3>{html.escape(method)}: posterior</h3>")
        fig = corner_figure(r, ch)
        name = f"corner_{slug}_{_slug(method)}.png"
        body.append(_img(save_png(fig, out / name), name, f"corner plot {method}"))
        close_figure(fig)
        body.append("<h4>Sampler diagnostics</h4>")
        body.append(_diagnostics_html(r))
    return body


def _kalibr_html(out: Path, gyro: list, accel: list, *, quantile: float, rate: float) -> list[str]:
    """Write ``imu.yaml`` (Kalibr, at the posterior `quantile`) and show it on the page."""
    text = kalibr_yaml(gyro or None, accel or None, quantile=quantile, update_rate=rate)
    atomic_write_text(out / "imu.yaml", text)
    return ["<h2>imu.yaml (Kalibr)</h2>", f"<pre>{html.escape(text)}</pre>"]


def _write_json(out: Path, channels: Sequence[ChannelReport], meta: Mapping | None) -> None:
    """``results.json``: every result, truth, Stable32 tables, claims and outliers by channel."""
    stability = {ch.name: list(ch.deviations) for ch in channels if ch.deviations}
    write_results_json(out / "results.json", {ch.name: list(ch.results) for ch in channels},
                       truth={ch.name: ch.truth for ch in channels}, meta=meta,
                       stability=stability or None,
                       claims={ch.name: list(ch.checks) for ch in channels if ch.checks} or None,
                       outliers={ch.name: getattr(ch, "outliers", None) for ch in channels})
