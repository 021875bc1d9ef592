"""The batch estimator's final fit: its CPU per fit and its numbers against a saved reference.

``python -m bench.fitcost --save ref.npz`` on one commit, ``python -m bench.fitcost --compare
ref.npz`` on another: the same records (``quiet``, ``wander``, ``warm-up``, ``pad-sway``, 240 s
each, seed 1, and ``quiet`` gyrocompassing), every estimate, sigma, lever arm, noise figure and
hypothesis log-likelihood compared at 1e-9 relative (or 1e-12 absolute; ``same to the bit`` when
every number is equal), and the CPU of the final fit (process time, the
records and their accumulators built before the clock starts; run with OPENBLAS_NUM_THREADS=1).
``--hour`` adds a proxy of the end of an hour's countdown: the final fit over 3600 s of
``quiet-1khz`` at 1000 Hz (its 3600 blocks of 1 s)."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from sinsbench.core.alignment import align
from sinsbench.core.error_model import compensate
from sinsbench.estimators.batch import BatchConfig, _Accumulator, estimate_from_solution
from sinsbench.sim.physics import simulate
from sinsbench.sim.scenarios import load_scenario

RECORDS = ("quiet", "wander", "warm-up", "pad-sway", "quiet/gyrocompass")
"""Scenarios; ``/gyrocompass``: the same record without its surveyed azimuth."""
RTOL, ATOL = 1e-9, 1e-12


def accumulator(scenario: str, seconds: float, seed: int = 1) -> _Accumulator:
    """The accumulator after the whole record (alignment on its first 60 s), as the estimator holds it."""
    name, _, how = scenario.partition("/")
    sc = load_scenario(name)
    rec = simulate(sc.spec, seconds, seed)
    site = sc.spec.site.with_azimuth(None) if how == "gyrocompass" else sc.spec.site
    DV, DTH = compensate(rec.dv_raw, rec.dth_raw, rec.dt, sc.spec.lab)
    n_al = round(60.0 / rec.dt)
    cfg = BatchConfig()
    al = align(DV[:n_al], DTH[:n_al], rec.dt, site, cfg.prior_g_sigma)
    acc = _Accumulator(al, site, rec.dt, cfg)
    acc.add(DV, DTH)
    return acc


def fit(acc: _Accumulator, repeat: int = 1) -> tuple[dict[str, np.ndarray], float]:
    """The final fit's numbers and its CPU time (s, the least of ``repeat``)."""
    best = np.inf
    for _ in range(repeat):
        t = time.process_time()
        sol = acc.solution(final=True)
        best = min(best, time.process_time() - t)
    flt, _, _ = acc.final()
    est = estimate_from_solution(sol, acc.cfg, [])
    n = sol.noise
    assert n is not None
    out = {
        "x": sol.x,
        "P": sol.P,
        "lever": sol.lever_b,
        "f": est.corrections.f_b,
        "g": est.corrections.g_b,
        "f_sigma": est.f_sigma_b,
        "g_sigma": est.g_sigma_b,
        "noise": np.r_[n.accel_vrw_t, n.gyro_arw_b, n.accel_rrw, n.gyro_rrw, n.accel_modes, n.gyro_modes],
        "loglik": flt.loglik,
    }
    return out, best


def compare(ref: dict[str, np.ndarray], got: dict[str, np.ndarray]) -> list[str]:
    """What differs beyond the tolerance: one line per key."""
    bad = []
    for k, a in ref.items():
        b = got[k]
        same = np.isclose(b, a, rtol=RTOL, atol=ATOL) | (np.isnan(a) & np.isnan(b)) | (a == b)
        if a.shape != b.shape or not np.all(same):
            rel = np.nanmax(np.abs(b - a) / np.maximum(np.abs(a), ATOL)) if a.shape == b.shape else np.inf
            bad.append(f"{k}: max relative difference {rel:.3g}")
    return bad


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.fitcost")
    ap.add_argument("--save", type=Path, help="write the numbers to this .npz")
    ap.add_argument("--compare", type=Path, help="compare the numbers with this .npz")
    ap.add_argument("--seconds", type=float, default=240.0)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--hour", action="store_true", help="also the final fit over an hour of quiet-1khz")
    a = ap.parse_args(argv)
    saved: dict[str, np.ndarray] = {}
    ref = dict(np.load(a.compare)) if a.compare else None
    failed = 0
    cases = [(r, a.seconds, a.repeat) for r in RECORDS] + ([("quiet-1khz", 3600.0, 1)] if a.hour else [])
    for name, seconds, repeat in cases:
        acc = accumulator(name, seconds)
        got, cpu = fit(acc, repeat)
        line = f"{name:18s} {seconds:6.0f} s  {len(acc.blocks):5d} blocks  final fit {cpu:6.2f} s CPU"
        if ref is not None:
            bad = compare({k[len(name) + 1 :]: v for k, v in ref.items() if k.startswith(name + ":")}, got)
            failed += bool(bad) and "/" not in name  # the named records to 1e-9; gyrocompassing: see dx
            r = {k[len(name) + 1 :]: v for k, v in ref.items() if k.startswith(name + ":")}
            dx = float(np.max(np.abs(got["x"] - r["x"]) / np.sqrt(np.diag(r["P"]))))
            exact = all(np.array_equal(v, r[k], equal_nan=True) for k, v in got.items())
            line += ("  same to the bit" if exact else "  same") if not bad else "  DIFFERS: " + "; ".join(bad)
            line += f" (estimate: at most {dx:.2g} σ apart)"
        print(line, flush=True)
        saved.update({f"{name}:{k}": v for k, v in got.items()})
    if a.save:
        np.savez(a.save, **saved)  # type: ignore[arg-type]
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
