"""Simulations with known truth beyond eq. (14) (issue 11): does components="auto" choose the
terms the data need, cover N, B, K, and keep its verdicts honest?

Scenarios (100 Hz, n samples each; the five-term base is a MEMS-like gyro):

* ``eq14``: the five terms only (how often is an extra term chosen?);
* ``ma``: a moving-average filter of 4-16 taps on the white noise, alone (N only) and mixed;
* ``sin``: a sinusoid of 0.1-5 s period carrying 5-50% of the AVAR at its peak;
* ``gm``: a Gauss-Markov term with Tc 1-100 s;
* ``lsb``: output quantized to an LSB of 0.3-1 sample sd;
* ``outl``: a few hundred outliers of 10-50 sigma (masked by the detector first, as
  ``noisefit analyze --outliers mask`` does);
* ``bw``: the white noise behind a second-order Butterworth low-pass at 0.1-0.4 of the
  Nyquist frequency (a MEMS part's digital low-pass), a filter of neither documented family:
  auto fits its shape with Sinusoid and GaussMarkov terms, and Q and N must then be "not
  assessable" where those sit in the filter's taus (:mod:`noisefit.avar_filter_shapes`).

Per dataset: the 90% interval of N, B, K (where reported, i.e. in the model and not an upper
limit) covers the truth?; where B is an upper limit, does the truth lie under it?; claims
``arw <= c`` and (where the truth has a B) ``bias_instability <= c`` with c = truth x (0.5,
0.7, 1.4, 2.0): a confident verdict (consistent/inconsistent at p >= 0.95) that the truth
contradicts?; the eq. (14) fit's predictive check flags misfit where a feature is present?;
which terms auto chose. Prints one table (the README's) and writes benchmarks/results/study_real_sensors.json.

Run: ``python benchmarks/study_real_sensors.py [--reps 3] [--n 60000]`` (one core, about
10-30 minutes at the defaults); more repetitions with new seeds: ``--rep-start 3 --out
more.json``, then ``--merge results/a.json results/more.json`` prints the pooled table
(``--oracle``: and N's coverage by an estimate that knows the truth's form: on the eq14 +
five rows the exact-covariance GLS estimate, on the N-only outl, ma and lsb rows the white
noise's own level).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import scipy.signal

import noisefit as nf
from noisefit import avar_model as am
from noisefit import theory
from noisefit.outliers import detect_outliers, mask_outliers
from noisefit.quantities import datasheet_factor

DT = 0.01
KINDS = ("eq14", "ma", "sin", "gm", "lsb", "outl", "bw")
BASE = nf.NoiseParams(Q=2e-4, N=0.01, B=2e-3, K=2e-4, R=0.0)


def scenario(kind: str, mixed: bool, rng, n: int):
    """(truth NoiseParams, extra terms, simulate kwargs, feature present)."""
    p = BASE if mixed else nf.NoiseParams(N=BASE.N)
    extra, kw = (), {}
    if kind == "ma":
        extra = (theory.MovingAverage(int(rng.integers(4, 17))),)
    elif kind == "sin":
        period = float(np.exp(rng.uniform(np.log(0.1), np.log(5.0))))
        f0 = 1.0 / period
        tau_pk = 0.371 / f0
        share = rng.uniform(0.05, 0.5)
        base_av = float(theory.avar(p, [round(tau_pk / DT) * DT or DT], dt=DT)[0])
        # A^2 * 0.525 = share/(1-share) * base at the peak
        A = float(np.sqrt(share / (1 - share) * base_av / am.SIN_PEAK))
        extra = (theory.Sinusoid(A, f0),)
    elif kind == "gm":
        Tc = float(np.exp(rng.uniform(np.log(1.0), np.log(100.0))))
        base_av = float(theory.avar(p, [round(1.89 * Tc / DT) * DT], dt=DT)[0])
        sigma = float(np.sqrt(base_av / am.GM_PEAK))     # GM about half the AVAR at its peak
        extra = (theory.GaussMarkov(sigma, Tc),)
    elif kind == "lsb":
        kw["lsb"] = float(rng.uniform(0.3, 1.0)) * p.N / np.sqrt(DT)
    elif kind == "outl":
        kw["outliers"] = (int(rng.integers(100, 400)), (10.0, 50.0))
    elif kind == "bw":
        kw["butter"] = float(rng.uniform(0.1, 0.4))     # cutoff / Nyquist
    return p, extra, kw, kind != "eq14"


def truth_n(N: float, lsb: float) -> float:
    """The white-noise coefficient of a rate output rounded to `lsb` (u): N_eff^2 = N^2 +
    dt lsb^2 / 12. For an LSB up to about the sample sd the rounding error is uniform, white
    and uncorrelated with the signal (Widrow & Kollar, Quantization Noise, 2008, ch. 4-5), so
    it is angle random walk in the output, not IEEE 952's quantization Q (which rounds the
    integrated angle). tests/test_extra_terms.py::test_lsb_quantization checks this by Monte
    Carlo."""
    return float(np.sqrt(N**2 + DT * lsb**2 / 12.0))


def run_one(kind, mixed, seed, n, steps):
    rng = np.random.default_rng(seed)
    p, extra, kw, present = scenario(kind, mixed, rng, n)
    fc = kw.pop("butter", None)
    y = nf.simulate(p if fc is None else p.replace(N=0.0), n, DT, seed=seed, extra=extra, **kw)
    if fc is not None:   # the white noise behind the Butterworth (unit DC gain: N unchanged)
        b, a = scipy.signal.butter(2, fc)
        y = y + scipy.signal.lfilter(b, a, nf.simulate(nf.NoiseParams(N=p.N), n, DT, seed=seed + 7))
    if kind == "outl":
        y = mask_outliers(y, detect_outliers(y, DT))
    av = nf.allan_variance(y, DT, units="deg/s")
    base = am.fit_max(av, am.AvarModel.make("QNBKR" if mixed else "QN", (), DT))
    post = nf.avar_posterior(av, components="auto", seed=seed, max_steps=steps)
    iv = post.interval(0.9)
    cover, bound, intervals = {}, {}, {}
    if "lsb" in kw:  # the rounding error of a rate output is white rate noise (see truth_n)
        p = p.replace(N=truth_n(p.N, kw["lsb"]))
    for name in "NBK":
        truth = getattr(p, name)
        if iv.get(name) is not None:
            intervals[name] = [iv[name][0], iv[name][1], bool(post.upper_limits.get(name))]
        if truth == 0 or iv.get(name) is None:
            continue
        if post.upper_limits.get(name):
            bound[name] = bool(truth <= iv[name][1])
        else:
            cover[name] = bool(iv[name][0] <= truth <= iv[name][1])
    claims = []
    quantities = [("arw", "N", "deg/sqrt(h)")] + ([("bias_instability", "B", "deg/h")] if p.B else [])
    for q, name, unit in quantities:
        value = getattr(p, name) * datasheet_factor(q, "deg/s", unit)[1]
        for f in (0.5, 0.7, 1.4, 2.0):
            chk = nf.check_datasheet(post, **{q: f"<= {value * f:.6g} {unit}"})
            v = chk["verdict"].iloc[0]
            wrong = (v == "consistent" and f < 1) or (v == "inconsistent" and f > 1)
            claims.append({"quantity": q, "factor": f, "verdict": v, "wrong": bool(wrong)})
    return {"kind": kind, "mixed": mixed, "seed": seed, "present": present,
            "base_misfit": len(base.misfit_taus) > 0, "chosen": list(post.fit.chosen),
            "truth_extra": [t.as_dict() for t in extra], "cover": cover, "bound": bound,
            "intervals": intervals, "claims": claims, "stand_ins": list(getattr(post.fit, "stand_ins", ())),
            "assessable": {n: am.assessability(post, n)[0] for n in "QN" if n in post.names},
            "final_misfit": int(post.predictive.check()["misfit"].sum())}


def gls_oracle(rows, n):
    """For the rows whose truth is eq. (14) ("eq14 + five", and "outl + five" on the series
    before its outliers, which the detector masks exactly): does the 90% interval of N from
    the generalised least-squares estimate with the exact AVAR covariance at the truth (the
    tensor of :mod:`noisefit.avar_likelihood`, linear in the squared parameters, so unbiased
    with a known sd) cover the truth, beside the posterior's? It tells the seeds whose data
    put N far out from a posterior that misses by itself. Per row: (kind, seed, the
    posterior covers, GLS covers, z of the GLS estimate)."""
    from noisefit.avar_likelihood import AvarLikelihood

    out = []
    for r in rows:
        if not r["mixed"] or r["kind"] not in ("eq14", "outl"):
            continue
        rng = np.random.default_rng(r["seed"])
        p, extra = scenario(r["kind"], True, rng, n)[:2]   # no extra terms; outliers left out
        av = nf.allan_variance(nf.simulate(p, n, DT, seed=r["seed"], extra=extra), DT)
        lik = AvarLikelihood.build(av.tau, n, DT)
        v = np.array([p.Q**2, p.N**2, p.B**2, p.K**2, p.R**2])
        cov = np.einsum("ijcd,c,d->ij", lik.T, v, v)
        U = lik.U[:, :4]
        W = np.linalg.inv(cov)
        C = np.linalg.inv(U.T @ W @ U)
        n2 = (C @ U.T @ W @ av.avar)[1]
        z = (np.sqrt(max(n2, 0.0)) - p.N) / (np.sqrt(C[1, 1]) / (2 * p.N))
        out.append((r["kind"], r["seed"], r["cover"]["N"], bool(abs(z) <= 1.6449), float(z)))
    return out


def white_oracle(rows, n):
    """For the N-only rows of "outl", "ma" and "lsb" (white rate noise the feature leaves
    readable): the exact estimate of the white-noise level from the white noise the sensor
    got, ``N_hat = sqrt(mean(w^2) dt)`` (w: the series without its outliers; before the moving
    average, whose filter draws no random numbers; the rounded output, whose error is white,
    see truth_n), sd ``N / sqrt(2 n)`` (chi-square with n dof). Per row: (kind, seed, the
    posterior covers, N_hat +- 1.645 sd covers, z of N_hat, the posterior interval's
    midpoint minus N_hat in those sd). It tells the seeds whose white noise itself lies far
    from the truth from a posterior that is shifted by itself."""
    out = []
    for r in rows:
        if r["mixed"] or r["kind"] not in ("outl", "ma", "lsb") or "N" not in r["cover"]:
            continue
        rng = np.random.default_rng(r["seed"])
        p, extra, kw, _ = scenario(r["kind"], False, rng, n)
        if r["kind"] == "outl":
            w = nf.simulate(p, n, DT, seed=r["seed"], extra=extra)
        elif r["kind"] == "ma":
            w = nf.simulate(p, n, DT, seed=r["seed"])
        else:
            w = nf.simulate(p, n, DT, seed=r["seed"], **kw)
            p = p.replace(N=truth_n(p.N, kw["lsb"]))
        n_hat, sd = float(np.sqrt(np.mean(w**2) * DT)), p.N / np.sqrt(2.0 * n)
        lo, hi = r["intervals"]["N"][:2]
        out.append((r["kind"], r["seed"], r["cover"]["N"], bool(abs(n_hat - p.N) <= 1.6449 * sd),
                    (n_hat - p.N) / sd, (0.5 * (lo + hi) - n_hat) / sd))
    return out


def filter_lines(rows):
    """Per "bw" scenario: how often Q and N are not assessable, and N's coverage where it is
    assessable and where not (a confident N must cover; a not-assessable one may miss)."""
    out = []
    for mixed in (False, True):
        rs = [r for r in rows if r["kind"] == "bw" and r["mixed"] == mixed and "assessable" in r]
        if not rs:
            continue
        ok = [r for r in rs if r["assessable"].get("N", True) and "N" in r["cover"]]
        na = [r for r in rs if not r["assessable"].get("N", True) and "N" in r["cover"]]
        q_na = sum(not r["assessable"].get("Q", True) for r in rs)
        out.append(f"bw{' + five' if mixed else ''}: Q not assessable {q_na}/{len(rs)}, N not "
                   f"assessable {len(na)}/{len(rs)}; N covered where assessable "
                   f"{sum(r['cover']['N'] for r in ok)}/{len(ok)}, where not "
                   f"{sum(r['cover']['N'] for r in na)}/{len(na)}")
    return "\n".join(out)


def table(rows):
    out = ["| scenario | datasets | cover N | cover B | cover K | B upper limit holds | "
           "wrong confident verdicts (ARW) | wrong confident verdicts (BI) | "
           "misfit flag (eq. 14 fit) | extra term chosen | chosen terms |",
           "|---|---|---|---|---|---|---|---|---|---|---|"]
    keys = sorted({(r["kind"], r["mixed"]) for r in rows})
    for kind, mixed in keys:
        rs = [r for r in rows if r["kind"] == kind and r["mixed"] == mixed]

        def cov(name, rs=rs):
            v = [r["cover"][name] for r in rs if name in r["cover"]]
            return f"{np.mean(v):.2f} ({len(v)})" if v else "-"

        def wrong(q, rs=rs):   # rows of runs before the BI claims have no "quantity": ARW
            cl = [c for r in rs for c in r["claims"] if c.get("quantity", "arw") == q]
            return f"{sum(c['wrong'] for c in cl)}/{len(cl)}" if cl else "-"

        held = [r["bound"]["B"] for r in rs if "B" in r.get("bound", {})]
        holds = f"{sum(held)}/{len(held)}" if held else "-"
        flag = f"{sum(r['base_misfit'] for r in rs)}/{len(rs)}"
        chose = f"{sum(bool(r['chosen']) for r in rs)}/{len(rs)}"
        terms = ", ".join(sorted({"+".join(r["chosen"]) or "none" for r in rs}))
        out.append(f"| {kind}{' + five' if mixed else ''} | {len(rs)} | {cov('N')} | {cov('B')} | "
                   f"{cov('K')} | {holds} | {wrong('arw')} | {wrong('bias_instability')} | "
                   f"{flag} | {chose} | {terms} |")
    return "\n".join(out)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--n", type=int, default=60_000)
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--kinds", default=",".join(KINDS))
    ap.add_argument("--five-only", action="store_true",
                    help="only the scenarios mixed with the five terms (X + five, eq14)")
    ap.add_argument("--rep-start", type=int, default=0,
                    help="first repetition (seeds differ per repetition): run 3..5 after 0..2")
    ap.add_argument("--out", default="study_real_sensors.json",
                    help="file name under benchmarks/results")
    ap.add_argument("--merge", nargs="+", metavar="JSON",
                    help="print the table of these earlier runs' files together, run nothing")
    ap.add_argument("--oracle", action="store_true",
                    help="with --merge: N's coverage by the exact-covariance GLS estimate on the "
                         "eq14 + five rows, and by the white noise's own level on the N-only "
                         "outl, ma, lsb rows, beside the posterior's (gls_oracle, white_oracle)")
    args = ap.parse_args()
    if args.merge:
        merged = [r for f in args.merge for r in json.loads(Path(f).read_text())["rows"]]
        print(table(merged))
        print(filter_lines(merged))
        if args.oracle:
            res = gls_oracle(merged, args.n)
            for kind in ("eq14", "outl"):
                g = [r for r in res if r[0] == kind]
                if g:
                    print(f"{kind} + five, N covered: posterior {sum(r[2] for r in g)}/{len(g)}, "
                          f"exact-covariance GLS {sum(r[3] for r in g)}/{len(g)}; GLS z per seed: "
                          + ", ".join(f"{r[1]} {r[4]:+.2f}" for r in g))
            white = white_oracle(merged, args.n)
            for kind in ("outl", "ma", "lsb"):
                w = [r for r in white if r[0] == kind]
                if w:
                    print(f"{kind} (N only), N covered: posterior {sum(r[2] for r in w)}/{len(w)}, "
                          f"the white noise's own estimate {sum(r[3] for r in w)}/{len(w)}; "
                          f"mean z of that estimate {np.mean([r[4] for r in w]):+.2f}, posterior "
                          f"midpoint minus it {np.mean([r[5] for r in w]):+.2f} sd")
        return
    rows = []
    t0 = time.perf_counter()
    for kind in args.kinds.split(","):
        ik = KINDS.index(kind)  # seeds by the kind, whichever kinds are run
        for mixed in ((True,) if kind == "eq14" or args.five_only else (False, True)):
            for r in range(args.rep_start, args.rep_start + args.reps):
                seed = 1000 * (ik + 1) + 10 * r + int(mixed)
                rows.append(run_one(kind, mixed, seed, args.n, args.steps))
                print(f"[{time.perf_counter() - t0:6.0f} s] {kind} mixed={mixed} rep {r}: "
                      f"chosen {rows[-1]['chosen']} cover {rows[-1]['cover']}", flush=True)
    print(table(rows))
    print(filter_lines(rows))
    out = Path(__file__).parent / "results" / args.out
    out.parent.mkdir(exist_ok=True)
    out.write_text(json.dumps({"args": vars(args), "rows": rows}, indent=1))


if __name__ == "__main__":
    main()
