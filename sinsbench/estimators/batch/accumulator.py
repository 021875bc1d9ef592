"""The batch fit's running sufficient statistics (:class:`_Accumulator`): the navigation at the
last whole block, the blocks observed (:class:`_Block`), the noise measured from second
differences, the running filter, and the final fit's three passes over the hypotheses
(method.md §6), kept up as the blocks come in a long countdown (:class:`_Fold`, method.md §4)."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from sinsbench.core.alignment import Alignment
from sinsbench.core.fitting import MIN_NOISE_DOF
from sinsbench.core.navigation import navigate
from sinsbench.core.site import Site
from sinsbench.estimators.batch.config import BatchConfig
from sinsbench.estimators.batch.filter import _Filter
from sinsbench.estimators.batch.hypotheses import (
    MOTION_COL,
    MOTION_DECISIVE,
    STEADY_PRIOR,
    THERMAL_MIN_CHANGE_C,
    WALK_MIN_BLOCKS,
    mixture,
    still_weight,
    walk_grid,
    walk_prior,
    walk_weights,
    wander_evidence,
    wander_weights,
    with_motion,
)
from sinsbench.estimators.batch.solution import BatchSolution, NoiseFigures


@dataclass
class _Block:
    samples: int
    y: NDArray[np.float64]
    z: float
    L: NDArray[np.float64]
    dT: float = math.nan  # the temperature change over the block, °C (block means; NaN: not carried)


FOLD_FROM_BLOCKS = 600
"""Blocks (10 minutes of 1 s blocks) from which the final fit's passes are kept up as the blocks
come (:class:`_Fold`): the fold started here has caught up about 450 blocks later; the final fit
of a record shorter than that runs its passes at the end (about 3 s of CPU at 1050 blocks)."""


FOLD_STEPS = 6
"""Filter steps a fold under way makes for each block that comes (besides the whole fold's):
started at ``c`` blocks it has ``c`` steps of pass 1 and of pass 2 to make, then pass 1's and
pass 3's up to the present ``N``, so it catches up at ``N = c (k + 1)/(k − 2)`` = 1.75 c, and
the final fit's noise is measured on 1/1.75² = 33 % to 1/1.75 = 57 % of the data."""


def _kept_configs(cfg: BatchConfig) -> tuple[BatchConfig, ...]:
    """The configurations whose final fits are kept up: ``cfg``'s, and where it tests the history's
    priors against the data (``prior_check``), the fit without them it tests them by
    (:func:`~sinsbench.estimators.batch.prior_check.checked_solution`)."""
    if cfg.prior_check and (cfg.accel_prior is not None or cfg.gyro_prior is not None):
        return cfg, replace(cfg, accel_prior=None, gyro_prior=None)
    return (cfg,)


class _Fold:
    """The final fit's passes (:meth:`_Accumulator.final`) over the first ``c`` blocks, with the
    noise measured on them, then kept up block by block: pass 1 and pass 2 over the ``c`` blocks
    measure the velocity random walk and choose the motions, pass 3 (the grid) runs over every
    block so far and then takes each one as it comes, and pass 1 goes on beside it (its motions
    are checked against the fold's at the end). A fold under way is advanced
    :data:`FOLD_STEPS` filter steps a block (:meth:`advance`), a whole one a step a block
    (:meth:`take`), so the final fit's cost is spread over the countdown."""

    def __init__(self, acc: _Accumulator, cfg: BatchConfig) -> None:
        self.cfg = cfg
        self.c = len(acc.blocks)
        qf_b, self.qth_b = acc._noise(acc._d2, acc._d2n)
        self.qv1 = self.qv = acc._qv_start(qf_b)  # pass 1's noise, the passes' after it
        self.pass1 = acc._pass1(cfg)
        self.flt: _Filter | None = None  # pass 2, then pass 3 (None: pass 1 is the fit)
        self.i1 = self.i = 0  # the next block of pass 1, of self.flt
        self.phase = "pass 1"  # then "pass 2", "catch up", "whole"
        self.motions: tuple[int, ...] | None = None
        self.thermal = False

    def copy(self) -> _Fold:
        c = object.__new__(_Fold)
        c.__dict__.update(self.__dict__)
        c.pass1 = self.pass1.copy()
        c.flt = None if self.flt is None else self.flt.copy()
        return c

    @property
    def whole(self) -> bool:
        """The fold has taken every block so far."""
        return self.phase == "whole"

    def _step(self, flt: _Filter, b: _Block, acc: _Accumulator, qv: NDArray[np.float64]) -> None:
        flt.step(b.samples * acc.dt, b.y, b.z, b.L, qv, self.qth_b, acc._heading_noise(), b.dT)

    def advance(self, acc: _Accumulator, steps: int) -> None:
        """Up to ``steps`` filter steps towards every block so far."""
        blocks = acc.blocks
        while steps > 0 and self.phase != "whole":
            if self.phase == "pass 1" and self.i1 < self.c:
                self._step(self.pass1, blocks[self.i1], acc, self.qv1)
                self.i1, steps = self.i1 + 1, steps - 1
            elif self.phase == "pass 1":
                self.qv, self.motions = acc._after_pass1(self.pass1, self.qv1, self.cfg)
                self.phase = "catch up" if self.motions is None else "pass 2"
                if self.motions is not None:
                    self.thermal = acc.temperature_term(blocks[: self.c]) == "thermal"
                    self.flt, self.i = acc._pass2(self.motions, self.thermal, self.cfg), 0
            elif self.phase == "pass 2" and self.i < self.c:
                assert self.flt is not None
                self._step(self.flt, blocks[self.i], acc, self.qv)
                self.i, steps = self.i + 1, steps - 1
            elif self.phase == "pass 2":
                assert self.flt is not None and self.motions is not None
                self.qv = acc._after_pass2(self.flt, self.qv, self.cfg)
                self.flt, self.i, self.phase = acc._pass3(self.motions, self.thermal, self.cfg), 0, "catch up"
            elif self.i1 < len(blocks):  # catching up: pass 1 goes on, pass 3 takes every block
                self._step(self.pass1, blocks[self.i1], acc, self.qv1)
                self.i1, steps = self.i1 + 1, steps - 1
            elif self.flt is not None and self.i < len(blocks):
                self._step(self.flt, blocks[self.i], acc, self.qv)
                self.i, steps = self.i + 1, steps - 1
            else:
                self.phase = "whole"

    def take(self, acc: _Accumulator) -> None:
        """Step the whole fold by the block just taken."""
        b = acc.blocks[-1]
        self._step(self.pass1, b, acc, self.qv1)
        if self.flt is not None:
            self._step(self.flt, b, acc, self.qv)
        self.i1 = self.i = len(acc.blocks)

    def answer(self, acc: _Accumulator) -> tuple[_Filter, NDArray[np.float64], NDArray[np.float64]] | None:
        """The fit over every block and the samples after them (the tail) with the fold's noise;
        None when the fold is not whole or all the data decide otherwise than it did (the motions
        from pass 1 over every block, the temperature term)."""
        if not self.whole or self.i1 != len(acc.blocks):
            return None
        tail = acc.tail
        rest = [tail] if tail is not None else []
        p1 = self.pass1.copy()
        acc._run(p1, rest, self.qv1, self.qth_b)
        qv, motions = acc._after_pass1(p1, self.qv1, self.cfg)
        if motions != self.motions:
            return None
        if motions is None:
            return p1, qv, self.qth_b
        if (acc.temperature_term() == "thermal") != self.thermal:
            return None
        assert self.flt is not None
        flt = self.flt.copy()
        acc._run(flt, rest, self.qv, self.qth_b)
        return flt, self.qv, self.qth_b


class _Accumulator:
    """The running sufficient statistics of the fit: the navigation state at the last whole block,
    the blocks observed so far (a few numbers each), the sums of the noise measurement, and the
    raw samples after the last whole block. Adding data costs what the data costs; an estimate
    costs the same at any length.

    Whatever the pieces the data come in, each block is compensated, navigated and summed on its
    own, so the state after the same samples is the same to the last bit (a session's previews
    and a replay without them agree, and a stage continues from its last preview)."""

    def __init__(
        self,
        alignment: Alignment,
        site: Site,
        dt: float,
        cfg: BatchConfig,
        comp: Callable[[NDArray[np.float64], NDArray[np.float64]], tuple[NDArray[np.float64], NDArray[np.float64]]]
        | None = None,
    ):
        self.al, self.site, self.dt, self.cfg = alignment, site, float(dt), cfg
        self.comp = comp
        self.C0 = alignment.C_bt
        self.w_t = site.w_ie_t(alignment.azimuth_rad)
        self.g = site.g
        self.m = max(1, round(cfg.block_seconds / dt))
        self.heading = cfg.heading_sigma_rad if alignment.method == "surveyed" else 1.0
        self.C = self.C0.copy()
        self.v = np.zeros(3)
        self.p = np.zeros(3)
        self.n = 0
        self.blocks: list[_Block] = []
        self.filter = _Filter(self.C0, self.w_t, self.g, cfg, self.heading)
        self._run_noise: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None  # its last (qv, qth)
        self._raw = np.zeros((0, 7))  # the samples after the last whole block, as given (dv, dth, T °C)
        self._T_last: float | None = None  # the last whole block's mean temperature, °C (None: no block yet)
        # second differences of the compensated increments: sums of squares per axis and their count
        self._d2 = np.zeros(6)
        self._d2n = 0
        self._last = np.zeros((0, 6))
        # the final fit kept up (:class:`_Fold`) under each configuration a final fit will take:
        # [the whole fold (None: not yet), the next one under way]
        self._folds: dict[BatchConfig, list[_Fold | None]] = {c: [None, None] for c in _kept_configs(cfg)}

    def copy(self) -> _Accumulator:
        c = object.__new__(_Accumulator)
        c.__dict__.update(self.__dict__)
        c.blocks = list(self.blocks)
        c.filter = self.filter.copy()
        c._folds = {k: [None if f is None else f.copy() for f in v] for k, v in self._folds.items()}
        return c

    # --- data ---
    def _compensate(self, X: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        return (X[:, :3], X[:, 3:6]) if self.comp is None else self.comp(X[:, :3], X[:, 3:6])

    def add(
        self, DV: NDArray[np.float64], DTH: NDArray[np.float64], temperature_c: NDArray[np.float64] | None = None
    ) -> None:
        """Append increments, shape (n, 3): raw (m/s, rad) when the accumulator compensates
        (``comp``), else compensated; ``temperature_c`` the block's temperature per sample, °C,
        shape (n,) (NaN where the link carried none; None: none at all)."""
        k = DV.shape[0]
        if k == 0:
            return
        T = np.full(k, np.nan) if temperature_c is None else np.asarray(temperature_c, dtype=float).reshape(k)
        X = np.concatenate([self._raw, np.c_[DV, DTH, T]])
        m = self.m
        whole = X.shape[0] // m
        for i in range(whole):
            B = X[i * m : (i + 1) * m]
            self._take_block(*self._compensate(B), self._block_dT(B[:, 6]))
        self._raw = X[whole * m :].copy()
        self.n += k

    def _block_dT(self, T: NDArray[np.float64]) -> float:
        """The temperature change (°C) a whole block stands for: its mean temperature less the
        last block's (0 for the first block; NaN where either carried none). The thermal model's
        bias is then ``b_end + k·(T̄ − T̄_end)`` at the blocks' means: the changes sum to the
        temperature's whole change (the 0.01 °C steps of the readings and CANopen's values held
        between 1 Hz polls average out, they do not add up)."""
        ok = np.isfinite(T)
        Tm = float(T[ok].mean()) if ok.any() else math.nan
        last, self._T_last = self._T_last, Tm
        return 0.0 if last is None and ok.any() else Tm - (math.nan if last is None else last)

    def _take_block(self, DV: NDArray[np.float64], DTH: NDArray[np.float64], dT: float = math.nan) -> None:
        Y = np.concatenate([self._last, np.c_[DV, DTH]])
        if Y.shape[0] >= 3:
            d2 = Y[2:] - 2.0 * Y[1:-1] + Y[:-2]
            self._d2 = self._d2 + np.einsum("ij,ij->j", d2, d2)
            self._d2n += d2.shape[0]
        self._last = Y[-2:].copy()
        nav = navigate(DV, DTH, self.dt, self.C, self.w_t, self.g, self.v)
        C = nav.C_bt[-1]
        self.p = self.p + nav.p_t[-1]
        self.blocks.append(_Block(DV.shape[0], self.p.copy(), _heading(C, self.C0), C - self.C0, dT))
        self.C, self.v = C, nav.v_t[-1]
        self._step_running()
        self._keep_up()

    def _keep_up(self) -> None:
        """The final fit kept up by the block just taken (:class:`_Fold`), under each
        configuration: the whole fold steps by it, the one under way makes its steps and, once
        whole, takes over and the next starts."""
        for cfg, slots in self._folds.items():
            whole, under_way = slots
            if whole is not None:
                whole.take(self)
            if under_way is None and whole is None and len(self.blocks) >= FOLD_FROM_BLOCKS:
                if np.all(np.isfinite(self._noise(self._d2, self._d2n)[1])):
                    under_way = _Fold(self, cfg)
            if under_way is not None:
                under_way.advance(self, FOLD_STEPS)
                if under_way.whole:
                    whole, under_way = under_way, _Fold(self, cfg)
            slots[:] = [whole, under_way]

    @property
    def fold(self) -> _Fold | None:
        """The whole fold of this configuration's final fit (None: none yet)."""
        slots = self._folds.get(self.cfg)
        return None if slots is None else slots[0]

    @property
    def tail(self) -> _Block | None:
        """The samples after the last whole block, navigated from its end (a preview's last,
        short block; never kept)."""
        if not self._raw.shape[0]:
            return None
        DV, DTH = self._compensate(self._raw)
        nav = navigate(DV, DTH, self.dt, self.C, self.w_t, self.g, self.v)
        C = nav.C_bt[-1]
        dT = self.blocks[-1].dT * DV.shape[0] / self.m if self.blocks else 0.0  # the last block's rate, held
        return _Block(DV.shape[0], self.p + nav.p_t[-1], _heading(C, self.C0), C - self.C0, dT)

    def fit_blocks(self) -> list[_Block]:
        """The blocks the final fit steps through: every whole block and the :attr:`tail`."""
        tail = self.tail
        return self.blocks + ([tail] if tail is not None else [])

    # --- noise ---
    def hf_noise(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """(VRW per accelerometer m²/s³, ARW per gyro rad²/s) from the second differences of the
        increments, every sample so far: white increments of variance σ² give var = 6σ², σ² = N²·dt.
        The block's LSBs are the floor (the rounding of the increments)."""
        d2s, d2n = self._d2, self._d2n
        if self._raw.shape[0]:  # the samples after the last whole block count too
            DV, DTH = self._compensate(self._raw)
            Y = np.concatenate([self._last, np.c_[DV, DTH]])
            if Y.shape[0] >= 3:
                d2 = Y[2:] - 2.0 * Y[1:-1] + Y[:-2]
                d2s, d2n = d2s + np.einsum("ij,ij->j", d2, d2), d2n + d2.shape[0]
        return self._noise(d2s, d2n)

    def _noise(self, d2s: NDArray[np.float64], d2n: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        if d2n == 0:
            return np.full(3, np.nan), np.full(3, np.nan)
        q = d2s / (6.0 * d2n * self.dt)
        if self.cfg.lsb is not None:
            dv_lsb, dth_lsb = self.cfg.lsb
            q = np.maximum(q, np.r_[np.full(3, dv_lsb**2), np.full(3, dth_lsb**2)] / (12.0 * self.dt))
        return q[:3], q[3:]

    def _heading_noise(self) -> float:
        lsb = self.cfg.lsb[1] if self.cfg.lsb is not None else 0.0
        return max(lsb, 1e-9)

    def _qv_start(self, qf_b: NDArray[np.float64]) -> NDArray[np.float64]:
        return np.asarray((self.C0**2) @ qf_b, dtype=float)

    # --- fits ---
    def _run(self, flt: _Filter, blocks: list[_Block], qv_t: NDArray[np.float64], qth_b: NDArray[np.float64]) -> None:
        hn = self._heading_noise()
        for b in blocks:
            flt.step(b.samples * self.dt, b.y, b.z, b.L, qv_t, qth_b, hn, b.dT)

    def running(self) -> tuple[_Filter, NDArray[np.float64], NDArray[np.float64]]:
        """The running filter, which took every whole block as it came (with the noise measured up
        to it, :meth:`_step_running`), then a copy of it over the samples after them: what a
        preview shows."""
        flt = self.filter.copy()
        tail = self.tail
        if tail is not None and self._run_noise is not None:
            self._run(flt, [tail], *self._run_noise)
        qv, qth = self._run_noise if self._run_noise is not None else (np.full(3, np.nan), np.full(3, np.nan))
        return flt, qv, qth

    def _step_running(self) -> None:
        """Step the running filter by the block just taken, with the noise measured from the
        blocks so far (second differences; the velocity random walk scaled by the filter's own
        innovations once they count): a function of the data alone, however they came."""
        qf_b, qth_b = self._noise(self._d2, self._d2n)
        if not np.all(np.isfinite(qth_b)):
            return
        qv = self._qv_start(qf_b)
        if self.filter.innov_n >= MIN_NOISE_DOF:
            qv = qv * self.filter.innov[0] / self.filter.innov_n
        self._run_noise = (qv, qth_b)
        self._run(self.filter, self.blocks[-1:], qv, qth_b)

    def final(self) -> tuple[_Filter, NDArray[np.float64], NDArray[np.float64]]:
        """The fit over all the data with the noise measured from its own residuals: pass 1 assumes
        steady biases, a swaying and a still launcher (:func:`with_motion`), starts from the
        second-difference noise and measures the velocity random walk from the likelier one's
        innovations; where one motion wins by :data:`MOTION_DECISIVE` the passes after hold its
        hypotheses alone, else both; pass 2 runs every pair of bias random walks of
        :data:`RANDOM_WALK_GRID` (gyros' × accelerometers', one batched pass of the filter) and
        re-measures the velocity random walk under the most likely pair; pass 3 runs the whole grid
        (:func:`walk_grid`: the walks and the wander states' hypotheses) with that noise. The
        returned filter holds every hypothesis with its log-likelihood; the solution averages them
        by their posterior weights (:func:`walk_weights`), so a walk the data hint at but cannot
        establish widens the sigma by as much as it is likely, instead of being kept or dropped
        whole.

        After :data:`FOLD_FROM_BLOCKS` blocks the passes are kept up as the blocks come
        (:class:`_Fold`, method.md §6): the last whole fold's filter, stepped by the samples after
        its last block, is the answer when its decisions (the motions, the temperature term) are
        the ones all the data make; else the passes run here over every block."""
        fold = self.fold
        if fold is not None:
            done = fold.answer(self)
            if done is not None:
                return done
        return self._passes(self.fit_blocks())

    def _pass1(self, cfg: BatchConfig | None = None) -> _Filter:
        """Pass 1's filter under ``cfg`` (default: :attr:`cfg`), not yet stepped: the floor
        hypothesis, swaying and still."""
        cfg = cfg or self.cfg
        return self._fresh(with_motion(cfg.floor_hypothesis(), (0, 1) if cfg.fit_still else (0,)), cfg)

    def _fresh(self, rw: NDArray[np.float64] | None = None, cfg: BatchConfig | None = None) -> _Filter:
        return _Filter(self.C0, self.w_t, self.g, cfg or self.cfg, self.heading, rw)

    def _after_pass1(
        self, flt: _Filter, qv: NDArray[np.float64], cfg: BatchConfig | None = None
    ) -> tuple[NDArray[np.float64], tuple[int, ...] | None]:
        """The velocity random walk re-measured by pass 1 and the motions the passes after hold
        (None: no walk grid, pass 1 is the fit)."""
        cfg = cfg or self.cfg
        lead = int(np.argmax(flt.loglik))  # the likelier motion measures the noise
        if flt.innov_n >= MIN_NOISE_DOF:
            qv = qv * flt.innov[lead] / flt.innov_n
        if not (cfg.fit_random_walk and flt.count >= max(MIN_NOISE_DOF + 1, WALK_MIN_BLOCKS)):
            return qv, None
        ll = flt.loglik
        both = ll.size == 2 and bool(np.all(np.isfinite(ll))) and abs(float(ll[1] - ll[0])) <= MOTION_DECISIVE
        return qv, ((0, 1) if both else (lead,))

    def _pass2(self, motions: tuple[int, ...], thermal: bool, cfg: BatchConfig | None = None) -> _Filter:
        """Pass 2's filter, not yet stepped: the walks alone (64 per motion)."""
        cfg = cfg or self.cfg
        return self._fresh(with_motion(walk_grid(replace(cfg, fit_wander=False), thermal), motions), cfg)

    def _after_pass2(
        self, many: _Filter, qv: NDArray[np.float64], cfg: BatchConfig | None = None
    ) -> NDArray[np.float64]:
        """The velocity random walk re-measured under pass 2's most likely walk pair by the walks'
        own prior (0.9 on steady), as before a stated spec was trusted 0.99: that prior weighs the
        final grid only."""
        best = int(np.argmax(many.loglik + np.log(walk_prior(many.rw, cfg or self.cfg, (STEADY_PRIOR, STEADY_PRIOR)))))
        if many.innov_n >= MIN_NOISE_DOF:
            qv = qv * many.innov[best] / many.innov_n
        return qv

    def _pass3(self, motions: tuple[int, ...], thermal: bool, cfg: BatchConfig | None = None) -> _Filter:
        """Pass 3's filter, not yet stepped: the whole grid."""
        cfg = cfg or self.cfg
        return self._fresh(with_motion(walk_grid(cfg, thermal), motions), cfg)

    def _passes(self, blocks: list[_Block]) -> tuple[_Filter, NDArray[np.float64], NDArray[np.float64]]:
        """The three passes over ``blocks`` (:meth:`final`)."""
        qf_b, qth_b = self.hf_noise()
        qv = self._qv_start(qf_b)
        flt = self._pass1()
        if not np.all(np.isfinite(qth_b)):
            return flt, qv, qth_b
        self._run(flt, blocks, qv, qth_b)
        qv, motions = self._after_pass1(flt, qv)
        if motions is None:
            return flt, qv, qth_b
        thermal = self.temperature_term(blocks) == "thermal"
        many = self._pass2(motions, thermal)
        self._run(many, blocks, qv, qth_b)
        qv = self._after_pass2(many, qv)
        many = self._pass3(motions, thermal)
        self._run(many, blocks, qv, qth_b)
        return many, qv, qth_b

    def temperature_term(self, blocks: list[_Block] | None = None) -> str:
        """What the final fit's wander grid does with the temperature: ``"thermal"`` (every block
        carried it and it changed by :data:`THERMAL_MIN_CHANGE_C` or more: the thermal hypotheses,
        :data:`MODE_THERMAL`) or ``"ramp: …"`` (the grid without them, the time ramps, and why: no
        temperature, missing in some blocks, e.g. CANopen before its first poll of 0x2011, or a
        steady one), over ``blocks`` (default: the final fit's, :meth:`fit_blocks`, so what the
        estimate reports is what its grid did)."""
        blocks = self.fit_blocks() if blocks is None else blocks
        missing = sum(1 for b in blocks if not math.isfinite(b.dT))
        if blocks and not missing:
            T = np.cumsum([0.0] + [b.dT for b in blocks])  # the blocks' mean temperatures less the first's
            change = float(T.max() - T.min())
            if change >= THERMAL_MIN_CHANGE_C:
                return "thermal"
            return f"ramp: the temperature changed by {change:.2f} °C (< {THERMAL_MIN_CHANGE_C:g} °C)"
        if missing == len(blocks):
            return "ramp: no temperature"
        return f"ramp: no temperature in {missing} of {len(blocks)} blocks"

    def solution(self, final: bool) -> BatchSolution:
        """The final fit's solution (:meth:`final`), or the running one a preview shows."""
        return self.solution_of(*(self.final() if final else self.running()), final=final)

    def solution_of(
        self, flt: _Filter, qv: NDArray[np.float64], qth: NDArray[np.float64], final: bool = True
    ) -> BatchSolution:
        """The solution from a fit's filter and the noise it ran with (``final``: the final fit's)."""
        cfg = self.cfg
        T = self.n * self.dt
        w = walk_weights(flt.loglik, flt.rw, cfg)
        x_all, P_all = mixture(w, *flt.end_estimates())
        x, P, lever = x_all[:9], P_all[:9, :9], x_all[9:]
        qf_rw, qg_rw = (float(v) for v in w @ flt.rw[:, :2])
        vf, vg = flt.prior_variances(T)
        pf, pg = math.sqrt(float(w @ vf)), math.sqrt(float(w @ vg))
        prior = np.r_[cfg.tilt_sigma_rad, cfg.tilt_sigma_rad, self.heading, np.full(3, pf), np.full(3, pg)]
        qf_b, _ = self.hf_noise()
        modes = [tuple(float(w[h == k].sum()) for k in range(4)) for h in (flt.rw[:, 2], flt.rw[:, 5])]
        several = np.unique(flt.rw[:, :MOTION_COL], axis=0).shape[0] > 1  # more than one wander hypothesis
        term = self.temperature_term() if final and cfg.fit_wander and several else None
        wb = None
        if several:
            wp = wander_weights(w, flt.rw, cfg)
            bf = wander_evidence(wp, cfg)
            wb = ((float(wp[0]), float(wp[1])), (float(bf[0]), float(bf[1])))
        noise = NoiseFigures(
            np.sqrt(qv),
            np.sqrt(qth),
            np.sqrt(qf_b),
            flt.count,
            math.sqrt(qf_rw),
            math.sqrt(qg_rw),
            modes[0],
            modes[1],
            term,
            wb,
            still_weight(w, flt.rw),
        )
        return BatchSolution(x, P, prior, self.al, T, max(flt.count - 1, 0), noise, lever)


def _heading(C: NDArray[np.float64], C0: NDArray[np.float64]) -> float:
    """The up component (rad) of the rotation from ``C0`` to ``C`` (tangent frame), small angles."""
    D = C @ C0.T
    return 0.5 * float(D[1, 0] - D[0, 1])
