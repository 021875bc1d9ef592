"""The batch fit's steady prior against σ/RMS: one final fit per seeded pad session, its hypotheses
averaged under each prior of a list (the fits are the same: the noise they run with is chosen
under the walks' own 0.9 prior whatever the spec; only the final grid's weights change).

    python -m bench.prior_sweep [--pad pad-sway warm-up wander] [--sessions 384] [--jobs 2]
        [--spec-from profile] [--priors 0.9 0.97 0.99 0.999] [--seed-offset 100000]

Per scenario and prior: batch RMS/bound, σ/RMS and σ/bound per observable axis (f_b X, g_b X, Y,
Z: the one-pose cases' vertical accelerometer and gyros), and the sessions the wander-beyond-spec
warning would flag (a Bayes factor above :data:`~sinsbench.session.review.WANDER_WARN_BAYES` in
either sensor group). The bound and the truth at the end are :mod:`bench.accuracy`'s
(:func:`~bench.accuracy.pad_bound`); the seeds are its own (``90000 + 1000·k + offset``, ``k``
the scenario's index in ``PAD_CASES``), so ``--seed-offset 100000`` gives the sessions of
docs/benchmarks.md "Round 4 — the final code"."""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from sinsbench.estimators import batch
from sinsbench.estimators.base import run_on_record
from sinsbench.session.review import WANDER_WARN_BAYES
from sinsbench.sim.physics import simulate

from .accuracy import PAD_CASES, T_STILL, _pad_spec, pad_bound, spec_config, true_hypothesis
from .common import machine, table

AXES = (0, 3, 4, 5)  # f_b X, g_b X, g_b Y, g_b Z: what one pose with the X axis up observes
AXIS_NAMES = ("f_b X", "g_b X", "g_b Y", "g_b Z")


def _session(name: str, seed: int, spec_from: str, priors: tuple[float, ...]) -> dict[str, np.ndarray]:
    """One record: per prior, the mixture's error (body axes, the vertical accelerometer projected
    on the up) and σ; the bound; the Bayes factor of a wander beyond the spec per group and prior."""
    spec = _pad_spec(name)
    cfg = spec_config(spec, spec_from)
    rec = simulate(spec, T_STILL, seed, start_s=PAD_CASES[name][0])
    bound, _ = pad_bound(spec, rec, true_hypothesis(spec, name))
    est = batch.BatchEstimator(spec.lab, spec.site, rec.dt, config=cfg)
    run_on_record(est, rec.dv_raw, rec.dth_raw, 60.0, rec.temperature_c)
    assert est._acc is not None
    flt, _, _ = est._acc.final()
    xs, Ps = flt.end_estimates()
    up_b = rec.C_rest.T @ np.array([0.0, 0.0, 1.0])
    truth = np.r_[up_b * (up_b @ rec.truth_end.f_b), rec.truth_end.g_b]
    err, sig, beyond = [], [], []
    for p in priors:
        w = batch.walk_weights(flt.loglik, flt.rw, cfg, steady=(p, p))
        x, P = batch.mixture(w, xs, Ps)
        f_b, g_b = x[3:6], x[6:9]
        e = np.r_[up_b * (up_b @ f_b), g_b] - truth
        s_f = math.sqrt(float(up_b @ P[3:6, 3:6] @ up_b))
        err.append(e[list(AXES)])
        sig.append(np.r_[s_f, np.sqrt(np.diag(P)[6:9])])
        beyond.append(batch.wander_evidence(batch.wander_weights(w, flt.rw, cfg), cfg, steady=(p, p)))
    return {"err": np.array(err), "sig": np.array(sig), "bound": bound[list(AXES)], "beyond": np.array(beyond)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--pad", nargs="*", default=["pad-sway", "warm-up", "wander"])
    ap.add_argument("--sessions", type=int, default=384)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--spec-from", default="profile", choices=("scenario", "profile", "none"))
    ap.add_argument("--priors", type=float, nargs="*", default=[0.9, 0.97, 0.99, 0.999])
    ap.add_argument("--seed-offset", type=int, default=100_000)
    args = ap.parse_args(argv)
    priors = tuple(args.priors)
    if not all(0.0 < p < 1.0 for p in priors):
        ap.error(f"--priors must lie strictly between 0 and 1, got {' '.join(map(str, priors))}")
    print(f"machine: {machine()}")
    ci = 1.96 / math.sqrt(2 * args.sessions)
    print(f"{args.sessions} sessions per scenario, ±{100 * ci:.0f} % (95 %) on an RMS; spec from {args.spec_from}\n")
    t0 = time.time()
    from concurrent.futures import ProcessPoolExecutor

    for name in args.pad:
        k = list(PAD_CASES).index(name)
        seed0 = 90_000 + 1000 * k + args.seed_offset
        seeds = list(range(seed0, seed0 + args.sessions))
        n = len(seeds)
        with ProcessPoolExecutor(args.jobs) as pool:
            per = list(pool.map(_session, [name] * n, seeds, [args.spec_from] * n, [priors] * n, chunksize=4))
        err = np.array([p["err"] for p in per])  # (sessions, priors, axes)
        sig = np.array([p["sig"] for p in per])
        bnd = np.sqrt(np.mean(np.array([p["bound"] for p in per]) ** 2, axis=0))
        beyond = np.array([p["beyond"] for p in per])  # (sessions, priors, groups)
        rows = []
        for i, p in enumerate(priors):
            rms = np.sqrt(np.mean(err[:, i] ** 2, axis=0))
            s = np.sqrt(np.mean(sig[:, i] ** 2, axis=0))
            warned = int(np.sum(np.any(beyond[:, i] > WANDER_WARN_BAYES, axis=1)))
            rows.append(
                [f"{p:g}"]
                + [f"{r:.2f} / {q:.2f} / {t:.2f}" for r, q, t in zip(rms / bnd, s / rms, s / bnd, strict=True)]
                + [f"{warned} of {n}"]
            )
        print(f"### {name} (seeds {seed0}–{seed0 + n - 1}): RMS/bound / σ/RMS / σ/bound\n")
        print(table(["steady prior", *AXIS_NAMES, "warned beyond spec"], rows))
        print()
    print(f"({time.time() - t0:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
