"""Calibration of the default AVAR posterior stratified by each term's share (issue 16.3).

Datasets as in calibration_avar.py (its generator: `_grades.draw_sensor`, one hour at 100 Hz,
deg/s; dataset i of seed s uses ``default_rng([s, i])``), each analysed with
``avar_posterior(av)``: components QNBKR and the default prior, what users get.

Per dataset and parameter a row: the truth; its *share* of the exact AVAR at its most
sensitive tau (the fitted tau where ``share / sqrt(2/edf)``, the term's contribution in
standard errors of the AVAR estimate, is largest) and that significance ``z``; the draws'
quantiles; and the upper-limit flag under each rule of
:func:`noisefit.posterior.upper_limits_from_avar` (``precision``, the default; ``knee``;
``share``, the former fixed 5% share). The reported 90% interval is (q05, q95), or (0, q90p)
for an upper limit, so the coverage of every rule is read from the same draws.

Bins of the share: absent (truth 0), < 1%, 1-5%, 5-25%, > 25%. Target: coverage 0.86-0.94
in every bin with at least 30 datasets.

    python benchmarks/calibration_shares.py --n 400 --seed 16        # run (resumable)
    python benchmarks/calibration_shares.py --focus Q --seed 17 \
        --out benchmarks/results/calibration_shares_focusQ.csv      # Q at 0.5-30% of AVAR(dt)
    python benchmarks/calibration_shares.py --report --out A.csv --out B.csv   # pooled tables

Prior experiments on the same datasets (same seeds): ``--knee-rule base`` (the default
prior with its knee at base_c; the default since the change it measured), ``--knee-rule
info`` (:class:`CurveInfoPrior`, each term's Jeffreys density from the curve's
information), ``--knee-rule former`` (the knee at 0.1 det_c, the default until then),
``--knee-factor F`` (the knee times F).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
import warnings
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent))

import _grades  # noqa: E402
from _resumable import run_datasets  # noqa: E402

import noisefit as nf  # noqa: E402
from noisefit.avar_path import avar_posterior  # noqa: E402
from noisefit.classic import lsq_params  # noqa: E402
from noisefit.params import NAMES  # noqa: E402
from noisefit.posterior import UPPER_LIMIT_RULES, upper_limits_from_avar  # noqa: E402
from noisefit.priors import LogUniformPrior, unit_curves  # noqa: E402
from noisefit.sampler import ConvergenceWarning  # noqa: E402

DEFAULT_OUT = HERE / "results" / "calibration_shares.csv"
QUANTS = (0.05, 0.10, 0.5, 0.90, 0.95)
FIELDS = (["dataset", "seed", "param", "truth", "present", "share", "z", "share_max",
           "tau_sens", "knee", "z05", "lsq", "corr_QN"] + [f"q{round(100 * q):02d}" for q in QUANTS]
          + ["q90p"] + [f"ul_{r}" for r in UPPER_LIMIT_RULES]
          + ["converged", "n_steps", "seconds", "tau_min"])
BINS = ((0.0, 0.01, "< 1%"), (0.01, 0.05, "1-5%"), (0.05, 0.25, "5-25%"), (0.25, 1.01, "> 25%"))
#: bins of z = share / sqrt(2/edf) at the most sensitive tau: the truth's size in standard
#: errors of the AVAR estimate (what the data can resolve), for the second table
Z_BINS = ((0.0, 1.0, "z < 1"), (1.0, 3.0, "z 1-3"), (3.0, 10.0, "z 3-10"), (10.0, np.inf, "z > 10"))


def true_shares(truth, av, tau_range):
    """name -> (share at the most sensitive fitted tau, z there, max share, that tau)."""
    keep = (av.tau >= tau_range[0] * (1 - 1e-9)) & (av.tau <= tau_range[1] * (1 + 1e-9))
    tau, edf = av.tau[keep], np.asarray(av.edf, float)[keep]
    rel = np.sqrt(2.0 / np.maximum(edf, 1.0))
    units = unit_curves(tau, av.dt)
    comp = {n: getattr(truth, n) ** 2 * units[n] for n in NAMES}
    tot = sum(comp.values())
    out = {}
    for n in NAMES:
        share = comp[n] / tot
        k = int(np.argmax(share / rel))
        out[n] = (float(share[k]), float(share[k] / rel[k]), float(share.max()), float(tau[k]))
    return out


def precision_quantile(samples, av, tau_range, q=0.05, draws=1000):
    """name -> the q quantile over draws of max_tau share / sqrt(2/edf) (the statistic of the
    "precision" upper-limit rule, so other thresholds can be read from the CSV)."""
    keep = (av.tau >= tau_range[0] * (1 - 1e-9)) & (av.tau <= tau_range[1] * (1 + 1e-9))
    tau, edf = av.tau[keep], np.asarray(av.edf, float)[keep]
    rel = np.sqrt(2.0 / np.maximum(edf, 1.0))
    units = unit_curves(tau, av.dt)
    total = samples["N"].shape[0]
    idx = np.linspace(0, total - 1, min(draws, total)).astype(int)
    comp = {n: samples[n][idx, None] ** 2 * units[n][None, :] for n in NAMES}
    tot = sum(comp.values())
    return {n: float(np.quantile(np.max(comp[n] / tot / rel, axis=1), q)) for n in NAMES}


FOCUS_SHARE = (0.005, 0.30)  # --focus Q: Q's share of AVAR(dt), log-uniform in this range
FOCUS = {"": None, "knee_factor": 1.0, "knee_rule": "default"}


def focus_q(truth, rng):
    """The sensor with Q replaced so that 3 Q^2/dt^2 is a share log-uniform in FOCUS_SHARE of
    the eq. (14) AVAR at tau = dt (the small-share bins the population rarely fills)."""
    from noisefit import theory

    rest = float(np.asarray(theory.avar(truth.replace(Q=0.0), np.array([_grades.DT]),
                                        dt=_grades.DT))[0])
    share = 10 ** rng.uniform(*np.log10(FOCUS_SHARE))
    q = math.sqrt(share / (1 - share) * rest * _grades.DT**2 / 3)
    return truth.replace(Q=q)


KNEE_RULES = ("default", "former", "base", "info")
FORMER_KNEE = 0.1  # the knee until the change: 0.1 det_c


class CurveInfoPrior(LogUniformPrior):
    """Experiment (--knee-rule info): each term's independence-Jeffreys density from the
    curve's information, the rest of the AVAR held at the observed curve a(tau): per decade of
    theta, p proportional to sqrt(sum_tau (edf/2) s_tau^2), s_tau = theta^2 u / (theta^2 u + a)
    (the Fisher information of theta^2 under the gamma likelihood, times theta^2). Tabulated
    on 801 points a term on the default prior's box; used through LogUniformPrior's interface
    (logpdf, sample, clip, log10_bounds, subset)."""

    def __init__(self, av, base):
        LogUniformPrior.__init__(self, base.bounds)
        tau, a = np.asarray(av.tau, float), np.asarray(av.avar, float)
        w = np.maximum(np.asarray(av.edf, float), 1.0) / 2
        units = unit_curves(tau, av.dt)
        grid, lps = [], []
        for n, (lo, hi) in base.bounds.items():
            x = np.linspace(np.log10(lo), np.log10(hi), 801)
            t2u = 10.0 ** (2 * x[:, None]) * units[n][None, :]
            f = np.sqrt(np.sum(w * (t2u / (t2u + a)) ** 2, axis=1))
            z = np.trapezoid(f, x)
            grid.append(x)
            lps.append(np.log(f / z))
        object.__setattr__(self, "grid", grid)
        object.__setattr__(self, "lp", lps)

    def subset(self, names):
        if tuple(names) != self.names:
            raise ValueError("CurveInfoPrior: the experiment samples every term")
        return self

    def logpdf(self, x):
        x = np.asarray(x, float)
        lb = self.log10_bounds
        inside = np.all((x >= lb[:, 0]) & (x <= lb[:, 1]), axis=-1)
        lp = sum(np.interp(x[..., j], g, l) for j, (g, l) in enumerate(zip(self.grid, self.lp)))
        return np.where(inside, lp, -np.inf)


def experiment_prior(av, rule: str, factor: float):
    """The prior of a paired experiment, on the default fitted taus: ``default`` the default
    prior; ``base`` its knee at base_c = lo / PRIOR_LO (the term alone explains the AVAR at
    its most constraining tau; what the default became); ``former`` its knee at FORMER_KNEE
    det_c, det_c = min_tau sqrt(avar sqrt(2/edf) / unit) (the term adds one standard error
    of the AVAR estimate at its most sensitive tau); ``info`` :class:`CurveInfoPrior`; the
    knee times `factor`."""
    from noisefit.avar_path import default_tau_range
    from noisefit.priors import PRIOR_LO, default_prior

    lo, hi = default_tau_range(av)
    fit_av = av.select(tau_min=lo, tau_max=hi)
    pr = default_prior(fit_av)
    if rule == "info":
        return CurveInfoPrior(fit_av, pr)
    knee = dict(pr.knee)
    if rule == "base":
        knee = {n: b[0] / PRIOR_LO for n, b in pr.bounds.items()}
    elif rule == "former":
        units = unit_curves(fit_av.tau, fit_av.dt)
        rel = np.sqrt(2.0 / np.maximum(np.asarray(fit_av.edf, float), 1.0))
        knee = {n: FORMER_KNEE * float(np.min(np.sqrt(fit_av.avar * rel / units[n])))
                for n in pr.names}
    return LogUniformPrior(pr.bounds, {n: k * factor for n, k in knee.items()})


def analyse(dataset: int, seed: int) -> list[dict]:
    rng = np.random.default_rng([seed, dataset])
    truth = _grades.draw_sensor(rng)
    if FOCUS[""] == "Q":
        truth = focus_q(truth, rng)
    y = nf.simulate(truth, _grades.N_SAMPLES, _grades.DT, seed=rng)
    av = nf.allan_variance(y, _grades.DT, units=_grades.UNITS)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        t0 = time.perf_counter()
        kw = {}
        if FOCUS["knee_factor"] != 1.0 or FOCUS["knee_rule"] != "default":
            kw["prior"] = experiment_prior(av, FOCUS["knee_rule"], FOCUS["knee_factor"])
        post = avar_posterior(av, seed=int(rng.integers(2**31)), **kw)
        sec = time.perf_counter() - t0
    tr = post.fit.tau_range
    shares = true_shares(truth, av, tr)
    fit_av = av.select(tau_min=tr[0], tau_max=tr[1])
    lsq = lsq_params(fit_av).as_dict()
    flags = {r: upper_limits_from_avar(post.samples, post.names, av, tr, prior=post.prior, rule=r)
             for r in UPPER_LIMIT_RULES}
    z05 = precision_quantile(post.samples, av, tr)
    lq, ln = np.log10(post.samples["Q"]), np.log10(post.samples["N"])
    corr = float(np.corrcoef(lq, ln)[0, 1])
    rows = []
    for n in post.names:
        s = post.samples[n]
        q = np.quantile(s, QUANTS)
        share, z, smax, ts = shares[n]
        row = {"dataset": dataset, "seed": seed, "param": n, "truth": getattr(truth, n),
               "present": getattr(truth, n) > 0, "share": share, "z": z, "share_max": smax,
               "tau_sens": ts, "knee": post.prior.knee.get(n, math.nan), "z05": z05[n], "lsq": lsq[n],
               "corr_QN": corr, "converged": post.diagnostics.converged,
               "n_steps": post.diagnostics.n_steps, "seconds": sec, "tau_min": tr[0]}
        row.update({f"q{round(100 * qq):02d}": v for qq, v in zip(QUANTS, q)})
        # the 90% quantile over the draws where the term is present: the reported upper
        # limit (Posterior.interval; it differs from q90 where the draws average a fit
        # without Q or B, noisefit.avar_term_average)
        row["q90p"] = post.interval(0.9)[n][1] if post.upper_limits[n] else q[QUANTS.index(0.90)]
        row.update({f"ul_{r}": flags[r][n] for r in UPPER_LIMIT_RULES})
        rows.append(row)
    return rows


def _q90p(df) -> np.ndarray:
    """The upper-limit end: q90 over the draws where the term is present (q90 in CSVs made
    before that column)."""
    if "q90p" not in df.columns:
        return df["q90"].to_numpy(float)
    return np.where(df["q90p"].isna(), df["q90"], df["q90p"]).astype(float)


def covered(df, rule: str) -> np.ndarray:
    """The reported 90% interval covers the truth: (q05, q95), or (0, q90p) for an upper limit."""
    ul = df[f"ul_{rule}"].astype(str) == "True"
    t = df["truth"].to_numpy(float)
    two = (df["q05"].to_numpy(float) <= t) & (t <= df["q95"].to_numpy(float))
    one = t <= _q90p(df)
    return np.where(ul, one, two)


def report(outs: list[Path]) -> None:
    import pandas as pd

    df = pd.concat([pd.read_csv(o) for o in outs], ignore_index=True)
    df = df.drop_duplicates(["dataset", "seed", "param"])
    df["present"] = df["present"].astype(str) == "True"
    n_sets = len(df[["seed", "dataset"]].drop_duplicates())
    per = df.groupby(["seed", "dataset"]).first()
    print(f"{n_sets} datasets (one hour at 100 Hz, _grades.draw_sensor), default prior; "
          f"median {np.median(per['seconds']):.1f} s per posterior, converged "
          f"{np.mean(per['converged'].astype(str) == 'True'):.3f}\n")
    print("Coverage of the reported 90% interval by the term's share of the AVAR at its most "
          "sensitive tau\n(n datasets; ul = fraction reported as upper limits); rules: "
          + ", ".join(UPPER_LIMIT_RULES))
    head = f"{'param':5s} {'bin':7s} {'n':>4s} " + " ".join(
        f"{'cov_' + r:>14s} {'ul':>5s}" for r in UPPER_LIMIT_RULES)
    print(head)
    for n in NAMES:
        s = df[df["param"] == n]
        groups = [("absent", s[~s["present"]])]
        for lo, hi, lab in BINS:
            g = s[s["present"] & (s["share"] >= lo) & (s["share"] < hi)]
            groups.append((lab, g))
        groups.append(("present", s[s["present"]]))
        for lab, g in groups:
            if g.empty:
                continue
            cells = []
            for r in UPPER_LIMIT_RULES:
                c = covered(g, r)
                se = math.sqrt(max(c.mean() * (1 - c.mean()), 1e-12) / len(c))
                ul = np.mean(g[f"ul_{r}"].astype(str) == "True")
                cells.append(f"{c.mean():6.3f} +-{se:5.3f} {ul:5.2f}")
            print(f"{n:5s} {lab:7s} {len(g):4d} " + " ".join(cells))
    print("\nThe same by z = share / sqrt(2/edf) at that tau (the truth in standard errors of the "
          "AVAR estimate), present terms; lo/hi miss = truth below / above the reported interval")
    print(f"{'param':5s} {'bin':7s} {'n':>4s} " + " ".join(
        f"{'cov_' + r:>14s} {'ul':>5s} {'lo/hi miss':>11s}" for r in UPPER_LIMIT_RULES))
    for n in NAMES:
        s = df[(df["param"] == n) & df["present"]]
        for lo, hi, lab in Z_BINS:
            g = s[(s["z"] >= lo) & (s["z"] < hi)]
            if g.empty:
                continue
            cells = []
            for r in UPPER_LIMIT_RULES:
                c = covered(g, r)
                se = math.sqrt(max(c.mean() * (1 - c.mean()), 1e-12) / len(c))
                ul = (g[f"ul_{r}"].astype(str) == "True").to_numpy()
                t = g["truth"].to_numpy(float)
                low = np.mean(~ul & (t < g["q05"].to_numpy(float)))
                high = np.mean(np.where(ul, t > _q90p(g),
                                        t > g["q95"].to_numpy(float)))
                cells.append(f"{c.mean():6.3f} +-{se:5.3f} {ul.mean():5.2f} {low:5.3f}/{high:5.3f}")
            print(f"{n:5s} {lab:7s} {len(g):4d} " + " ".join(cells))
    print("\nMedian log10(posterior median / truth) and log10(lsq / truth) by bin (present terms; "
          "bias), and the share of truths below q05 / above q95")
    for n in NAMES:
        s = df[(df["param"] == n) & df["present"]]
        for lo, hi, lab in BINS:
            g = s[(s["share"] >= lo) & (s["share"] < hi)]
            if len(g) < 5:
                continue
            t = g["truth"].to_numpy(float)
            b = np.median(np.log10(g["q50"].to_numpy(float) / t))
            lq = g["lsq"].to_numpy(float)
            bl = np.median(np.log10(np.where(lq > 0, lq, np.nan) / t)[lq > 0]) if (lq > 0).any() else math.nan
            below = np.mean(t < g["q05"].to_numpy(float))
            above = np.mean(t > g["q95"].to_numpy(float))
            print(f"{n:5s} {lab:7s} {len(g):4d}  post {b:+.4f}  lsq {bl:+.4f}  "
                  f"truth<q05 {below:.3f}  truth>q95 {above:.3f}")


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, default=400)
    ap.add_argument("--seed", type=int, default=16)
    ap.add_argument("--out", type=Path, action="append", default=None)
    ap.add_argument("--shard", default="0/1")
    ap.add_argument("--report", action="store_true")
    ap.add_argument("--focus", default="", choices=["", "Q"],
                    help="Q: replace Q by a share of AVAR(dt) log-uniform in 0.5-30%%")
    ap.add_argument("--knee-factor", type=float, default=1.0,
                    help="experiment: the default prior with its knee times this factor")
    ap.add_argument("--knee-rule", default="default", choices=KNEE_RULES,
                    help="experiment: default = the default prior; base = knee at base_c; former = "
                         "knee at 0.1 det_c (the default until 2026-12-17); info = each "
                         "term's Jeffreys density from the curve's information")
    a = ap.parse_args(argv)
    FOCUS[""] = a.focus or None
    FOCUS["knee_factor"] = a.knee_factor
    FOCUS["knee_rule"] = a.knee_rule
    outs = a.out or [DEFAULT_OUT]
    if a.report:
        report(outs)
        return
    k, K = (int(v) for v in a.shard.split("/"))
    run_datasets(analyse, FIELDS, a.n, a.seed, outs[0], (k, K))
    report(outs)


if __name__ == "__main__":
    main()
