"""The simulated block's physics: what a SINS-R1 standing on its launcher reads, in raw counts.

Given the site, the block's true attitude, the coefficient set stored in it (``lab``) and its
*true* coefficient set (the lab set after drift), :func:`simulate` produces the raw increment
counts the real block would stream (ICD §1): Earth rate and gravity through the true attitude,
white noise (velocity and angle random walk), bias wander (first-order Gauss–Markov bias
instability and a bias random walk: rate random walk of the gyros, acceleration random walk of the
accelerometers), a turn-on bias drawn per power-up, random vibration along a body axis or along
all three from a flat PSD band, bumps (a translational jolt and an optional permanent turn), the
sway of the launcher (:class:`Sway`: modes and gusts about a pivot, the block on a lever arm
above it), a warm-up temperature curve with bias and scale-factor temperature coefficients
(:class:`Thermal`), the exact inverse of the error model with the true coefficients, and
quantization with carry. Everything is vectorised over samples and deterministic for a given seed.

What is continuous over a power-up: the processes that have a memory — the sway (modes and
gusts), the bias wander (Gauss–Markov and random walk) and the temperature — are functions of the
time since power-up and of the power-up's seed (``power_seed`` of :func:`simulate`), generated on
a fixed time grid from keyed random streams, so a power-up simulated in chunks (as the virtual
block does) joins without a step. White noise and vibration are drawn per chunk (``seed``): they
have no memory to break.

Simplifications (the increments are formed per sample from rates at the sample, no coning or
sculling, except under sway, where the angle increments are the exact rotation between the
sample's two attitudes; vibration is generated at the sample rate and band-limited below
0.45 × the sample rate, so its rectification through unequal ``S+``/``S-`` happens per sample:
a 200 Hz block sees a 20–200 Hz pad vibration only from 20 to 90 Hz, at the band's PSD, i.e.
√(70/180) = 0.62 of its rms, the part above 90 Hz is left out rather than folded in; the bias
wander is exact on its grid, 0.1 s or finer, and linear between grid points) are the
simulator's, not the block's.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import NDArray

from sinsbench.core.attitude import (
    quat_conjugate,
    quat_from_matrix,
    quat_from_rotvec,
    quat_multiply,
    quat_normalize,
    quat_to_matrix,
    quat_to_rotvec,
    rodrigues_coefficients,
    rotation_matrix,
    tangent_from_up_and_reference,
)
from sinsbench.core.coefficients import CoefficientSet, Corrections
from sinsbench.core.earth import gravity_t
from sinsbench.core.error_model import compensate_accel, compensate_gyro, raw_from_true
from sinsbench.core.site import Site
from sinsbench.core.units import G0


def _shipped_dv_lsb() -> float:
    """The shipped SINS-R1's velocity increment LSB, m/s (its EDS, 0x2000 sub 2)."""
    from sinsbench.files.device_profile import load_profile

    return load_profile().dv_lsb


def _shipped_dth_lsb() -> float:
    """The shipped SINS-R1's angle increment LSB, rad (its EDS, 0x2000 sub 3)."""
    from sinsbench.files.device_profile import load_profile

    return load_profile().dth_lsb


@dataclass(frozen=True)
class NoiseModel:
    """Sensor noise, SI.

    Attributes:
        accel_vrw: velocity random walk, m/s/√s.
        gyro_arw: angle random walk, rad/√s.
        accel_bias_instability: 1σ of the accelerometer Gauss–Markov bias, m/s².
        accel_bias_tau: its correlation time, s.
        gyro_bias_instability: 1σ of the gyro Gauss–Markov bias, rad/s.
        gyro_bias_tau: its correlation time, s.
        accel_turn_on: 1σ of the accelerometer turn-on bias, drawn once per power-up, m/s².
        gyro_turn_on: 1σ of the gyro turn-on bias, rad/s.
        accel_rrw: acceleration random walk (the accelerometer bias random walk), m/s²/√s: the
            bias moves by ``accel_rrw·√t`` (1σ per axis) in ``t`` seconds from 0 at power-up.
        gyro_rrw: rate random walk (the gyro bias random walk), rad/s/√s.

    The Gauss–Markov bias starts each power-up from its stationary distribution (1σ
    ``*_bias_instability``); the random walk starts from zero (the turn-on bias is its start).
    """

    accel_vrw: float = 0.0
    gyro_arw: float = 0.0
    accel_bias_instability: float = 0.0
    accel_bias_tau: float = 300.0
    gyro_bias_instability: float = 0.0
    gyro_bias_tau: float = 300.0
    accel_turn_on: float = 0.0
    gyro_turn_on: float = 0.0
    accel_rrw: float = 0.0
    gyro_rrw: float = 0.0


@dataclass(frozen=True)
class Vibration:
    """Random vibration along one body axis, or along all three: flat acceleration PSD over a band.

    The band is clipped to 0.45 × the block's sample rate (the increments are generated at the
    sample rate): a 1000 Hz block sees all of a 20–200 Hz pad vibration, a 200 Hz block only its
    20–90 Hz part (at the same PSD, so √(70/180) = 0.62 of the rms), a 100 Hz block 20–45 Hz.

    Attributes:
        axis_b: body direction of the vibration (unit vector), or None: each body axis vibrates
            independently with this PSD (the rms per axis is :attr:`rms_m_s2`).
        psd_g2_per_hz: one-sided acceleration PSD, g²/Hz (per axis).
        band_hz: (low, high) edges of the band, Hz.
        start_s, duration_s: when it acts, s from power-up.
    """

    axis_b: NDArray[np.float64] | None
    psd_g2_per_hz: float
    band_hz: tuple[float, float]
    start_s: float
    duration_s: float

    @property
    def rms_m_s2(self) -> float:
        """RMS acceleration of the band, m/s² (per axis; before clipping to the sample rate's band)."""
        return G0 * float(np.sqrt(self.psd_g2_per_hz * (self.band_hz[1] - self.band_hz[0])))


@dataclass(frozen=True)
class Bump:
    """A knock during the countdown: one full sine period of acceleration along ``axis_b`` (net
    velocity change zero) and an optional permanent turn of ``rotation_rad`` about
    ``rotation_axis_b`` over the same ``duration_s``.

    Attributes:
        time_s: start, s from power-up.
        axis_b: body direction of the jolt (unit vector).
        peak_m_s2: peak acceleration, m/s².
        duration_s: length, s.
        rotation_rad: permanent attitude change, rad.
        rotation_axis_b: body axis of that turn (unit vector).
    """

    time_s: float
    axis_b: NDArray[np.float64]
    peak_m_s2: float
    duration_s: float
    rotation_rad: float = 0.0
    rotation_axis_b: NDArray[np.float64] = field(default_factory=lambda: np.array([0.0, 0.0, 1.0]))


@dataclass(frozen=True)
class SwayMode:
    """One mode of the launcher's sway: a sinusoidal rotation about a horizontal axis at the pivot.

    Attributes:
        axis_t: rotation axis, a unit horizontal vector in the tangent frame (axis 1 at the site's
            azimuth, axis 2 90° left of it, axis 3 up: ``axis_t[2]`` is 0).
        amplitude_rad: peak rotation, rad.
        freq_hz: frequency, Hz.
        phase_rad: phase at power-up, rad (the mode is ``amplitude·sin(2π f t + phase)``).
    """

    axis_t: NDArray[np.float64]
    amplitude_rad: float
    freq_hz: float
    phase_rad: float = 0.0

    def __post_init__(self) -> None:
        a = np.asarray(self.axis_t, dtype=float)
        if a.shape != (3,) or not np.all(np.isfinite(a)) or abs(float(np.linalg.norm(a)) - 1.0) > 1e-9:
            raise ValueError(f"a sway mode's axis must be a unit vector in the tangent frame, got {self.axis_t!r}")
        if abs(a[2]) > 1e-9:
            raise ValueError(f"a sway mode's axis must be horizontal (its up component 0), got {list(a)}")
        if not (np.isfinite(self.amplitude_rad) and self.amplitude_rad >= 0):
            raise ValueError(f"a sway mode's amplitude must be ≥ 0 rad, got {self.amplitude_rad!r}")
        if not (np.isfinite(self.freq_hz) and self.freq_hz > 0):
            raise ValueError(f"a sway mode's frequency must be > 0 Hz, got {self.freq_hz!r}")
        object.__setattr__(self, "axis_t", a)


_GUST_COMPONENTS = 64
"""Sinusoids per horizontal axis in the gust process (random frequencies in the band, random phases)."""


@dataclass(frozen=True)
class Sway:
    """The launcher's sway: rotation about a pivot below the block, as a sum of modes and gusts.

    The rotation vector at the pivot, in the tangent frame, is ``θ_t(t)`` = the sum of the modes
    plus gusts: on each horizontal tangent axis independently a band-limited random rotation of
    rms ``gust_rms_rad``, flat over ``gust_band_hz`` (a sum of :data:`_GUST_COMPONENTS` sinusoids
    with frequencies and phases drawn from the power-up's seed: smooth, with exact derivatives, a
    function of the time since power-up). The attitude is ``C_bt(t) = R(θ_t(t)) · C_bt0``; the
    block, ``lever_arm_m`` above the pivot (along up), moves by ``r_t = (R(θ_t) − I)·[0, 0, L]``
    and feels ``d²r_t/dt²`` (tangential and centripetal) on top of gravity.

    Attributes:
        modes: the deterministic modes.
        gust_rms_rad: rms of the gust rotation per horizontal axis, rad.
        gust_band_hz: (low, high) of the gusts' flat spectrum, Hz.
        lever_arm_m: height of the block above the pivot, m.
    """

    modes: tuple[SwayMode, ...] = ()
    gust_rms_rad: float = 0.0
    gust_band_hz: tuple[float, float] = (0.1, 1.0)
    lever_arm_m: float = 0.0

    def __post_init__(self) -> None:
        lo, hi = self.gust_band_hz
        if not (np.isfinite(self.gust_rms_rad) and self.gust_rms_rad >= 0):
            raise ValueError(f"the gust rms must be ≥ 0 rad, got {self.gust_rms_rad!r}")
        if not (0 < lo < hi and np.isfinite(hi)):
            raise ValueError(f"the gust band must be (low, high) with 0 < low < high Hz, got {self.gust_band_hz!r}")
        if not np.isfinite(self.lever_arm_m):
            raise ValueError(f"the lever arm must be finite, got {self.lever_arm_m!r}")

    @property
    def active(self) -> bool:
        """Whether the sway moves the block at all."""
        return self.gust_rms_rad > 0 or any(m.amplitude_rad > 0 for m in self.modes)

    def rotation(self, t: NDArray[np.float64], seed: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``(θ_t, dθ_t/dt)`` at times ``t`` (s since power-up), rad and rad/s, shape (n, 3) each,
        for the power-up of ``seed`` (the gusts' frequencies and phases)."""
        t = np.asarray(t, dtype=float)
        th = np.zeros((t.shape[0], 3))
        thd = np.zeros((t.shape[0], 3))
        for m in self.modes:
            w = 2 * np.pi * m.freq_hz
            arg = w * t + m.phase_rad
            th += np.multiply.outer(m.amplitude_rad * np.sin(arg), m.axis_t)
            thd += np.multiply.outer(m.amplitude_rad * w * np.cos(arg), m.axis_t)
        if self.gust_rms_rad > 0:
            rng = np.random.default_rng([seed, _STREAM_GUST])
            lo, hi = self.gust_band_hz
            amp = np.full(_GUST_COMPONENTS, self.gust_rms_rad * np.sqrt(2.0 / _GUST_COMPONENTS))
            for axis in (0, 1):
                f = rng.uniform(lo, hi, _GUST_COMPONENTS)
                ph = rng.uniform(0.0, 2 * np.pi, _GUST_COMPONENTS)
                g, gd = _multisine(t, 2 * np.pi * f, ph, amp)
                th[:, axis] += g
                thd[:, axis] += gd
        return th, thd

    def lever_velocity_t(
        self,
        t: NDArray[np.float64],
        seed: int,
        rotation: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None,
    ) -> NDArray[np.float64]:
        """``dr_t/dt`` of the block at times ``t``: the lever arm's velocity, tangent frame, m/s,
        shape (n, 3). ``r_t = (R(θ) − I)·[0, 0, L]``, so ``dr_t/dt = ω_t × (R(θ)·[0, 0, L])`` with
        ``ω_t = J(θ)·dθ/dt`` (the left Jacobian of SO(3): exact for any angle). ``rotation``:
        :meth:`rotation` at ``t`` when the caller has it already."""
        th, thd = self.rotation(t, seed) if rotation is None else rotation
        e = np.array([0.0, 0.0, self.lever_arm_m])
        s, a, b = rodrigues_coefficients(th)
        c1 = np.cross(th, e)
        Re = e + s[:, None] * c1 + a[:, None] * np.cross(th, c1)
        c2 = np.cross(th, thd)
        omega = thd + a[:, None] * c2 + b[:, None] * np.cross(th, c2)
        return np.asarray(np.cross(omega, Re), dtype=np.float64)


def _multisine(
    t: NDArray[np.float64], w: NDArray[np.float64], ph: NDArray[np.float64], amp: NDArray[np.float64], block: int = 1024
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``Σ amp·sin(w t + ph)`` and its time derivative at times ``t``. On a uniform grid (the
    samples) by phasors, ``exp(i(w t_0 + ph))·exp(i w j dt)``, one table of ``block`` offsets for
    every block: a complex product per term instead of a sine and a cosine."""
    n = t.shape[0]
    out = np.empty(n)
    outd = np.empty(n)
    dt = float(t[-1] - t[0]) / (n - 1) if n > 1 else 0.0
    uniform = n > block and dt > 0 and np.abs(t - (t[0] + np.arange(n) * dt)).max() < 1e-9
    E = np.exp(1j * np.multiply.outer(np.arange(block) * dt, w)) if uniform else None
    for s0 in range(0, n, block):
        m = min(block, n - s0)
        if E is not None:
            Z = E[:m] * np.exp(1j * (w * t[s0] + ph))
        else:
            Z = np.exp(1j * (np.multiply.outer(t[s0 : s0 + m], w) + ph))
        out[s0 : s0 + m] = Z.imag @ amp
        outd[s0 : s0 + m] = Z.real @ (amp * w)
    return out, outd


@dataclass(frozen=True)
class Thermal:
    """A block that warms up after power-up, with temperature coefficients of bias and scale factor.

    The temperature ``T(t) = end_c + (start_c − end_c)·exp(−t/tau_s)`` (t since power-up, °C). The
    lab calibration holds at ``lab_c``: away from it the biases move by ``*_bias_tc·(T − lab_c)``
    and the scale factors by the factor ``1 + *_scale_tc·(T − lab_c)`` (per body axis).

    Attributes:
        start_c, end_c: temperature at power-up and the one it settles to, °C.
        tau_s: time constant of the warm-up, s.
        lab_c: temperature of the lab calibration, °C.
        accel_bias_tc: accelerometer bias temperature coefficient, m/s²/°C, shape (3,).
        gyro_bias_tc: gyro bias temperature coefficient, rad/s/°C, shape (3,).
        accel_scale_tc: accelerometer scale-factor temperature coefficient, 1/°C, shape (3,).
        gyro_scale_tc: gyro scale-factor temperature coefficient, 1/°C, shape (3,).
        fluctuation_c: 1σ of a slow random fluctuation about the curve (air, sun, the pad's
            equipment), °C: a first-order Gauss–Markov process of the power-up, continuous over it.
        fluctuation_tau_s: its correlation time, s.
    """

    start_c: float
    end_c: float
    tau_s: float
    lab_c: float = 25.0
    accel_bias_tc: NDArray[np.float64] = field(default_factory=lambda: np.zeros(3))
    gyro_bias_tc: NDArray[np.float64] = field(default_factory=lambda: np.zeros(3))
    accel_scale_tc: NDArray[np.float64] = field(default_factory=lambda: np.zeros(3))
    gyro_scale_tc: NDArray[np.float64] = field(default_factory=lambda: np.zeros(3))
    fluctuation_c: float = 0.0
    fluctuation_tau_s: float = 60.0

    def __post_init__(self) -> None:
        if not (np.isfinite(self.tau_s) and self.tau_s > 0):
            raise ValueError(f"the warm-up time constant must be > 0 s, got {self.tau_s!r}")
        if not (np.isfinite(self.fluctuation_c) and self.fluctuation_c >= 0):
            raise ValueError(f"the temperature fluctuation must be ≥ 0 °C, got {self.fluctuation_c!r}")
        if not (np.isfinite(self.fluctuation_tau_s) and self.fluctuation_tau_s > 0):
            raise ValueError(f"the fluctuation's correlation time must be > 0 s, got {self.fluctuation_tau_s!r}")
        for name in ("accel_bias_tc", "gyro_bias_tc", "accel_scale_tc", "gyro_scale_tc"):
            v = np.asarray(getattr(self, name), dtype=float)
            if v.shape != (3,) or not np.all(np.isfinite(v)):
                raise ValueError(f"Thermal.{name} must be 3 finite numbers, got {getattr(self, name)!r}")
            object.__setattr__(self, name, v)

    def temperature(self, t: NDArray[np.float64], seed: int | None = None) -> NDArray[np.float64]:
        """``T(t)``, °C, at times ``t`` (s since power-up): the warm-up curve, plus the power-up
        ``seed``'s fluctuation when it is given (and ``fluctuation_c`` > 0)."""
        t = np.asarray(t, dtype=float)
        T = self.end_c + (self.start_c - self.end_c) * np.exp(-t / self.tau_s)
        if seed is not None and self.fluctuation_c > 0:
            T = T + gauss_markov_at(t, seed, _STREAM_TEMPERATURE, self.fluctuation_c, self.fluctuation_tau_s)[:, 0]
        return np.asarray(T, dtype=np.float64)


# Keys of the random streams of a power-up's continuous processes (see _keyed_normals).
_STREAM_GM_ACCEL, _STREAM_GM_GYRO, _STREAM_RW_ACCEL, _STREAM_RW_GYRO, _STREAM_GUST = 1, 2, 3, 4, 5
_STREAM_TEMPERATURE = 6
_KEYED_BLOCK = 4096
_RW_STEP_S = 0.1


def _keyed_normals(seed: int, stream: int, m: int) -> NDArray[np.float64]:
    """The first ``m`` (3-vector) standard normals of stream ``stream`` of the power-up ``seed``:
    drawn in keyed blocks, so the first values never depend on how many are asked for."""
    blocks = [
        np.random.default_rng([seed, stream, b]).standard_normal((_KEYED_BLOCK, 3))
        for b in range(-(-m // _KEYED_BLOCK))
    ]
    return np.concatenate(blocks)[:m] if blocks else np.zeros((0, 3))


def _interp_grid(values: NDArray[np.float64], step: float, t: NDArray[np.float64]) -> NDArray[np.float64]:
    """Linear interpolation of grid ``values`` (at ``j·step``, shape (J, 3)) at times ``t``."""
    x = np.asarray(t, dtype=float) / step
    j = np.clip(np.floor(x).astype(np.int64), 0, values.shape[0] - 2)
    u = (x - j)[:, None]
    return np.asarray(values[j] * (1 - u) + values[j + 1] * u, dtype=np.float64)


def gauss_markov_at(t: NDArray[np.float64], seed: int, stream: int, sigma: float, tau: float) -> NDArray[np.float64]:
    """(n, 3) first-order Gauss–Markov process (stationary 1σ ``sigma``, correlation time ``tau`` s)
    at times ``t`` (s since power-up) of the power-up ``seed``: exact on a grid of ``tau/50``
    (0.1 s at most, 1 ms at least) from its stationary start at power-up, linear between."""
    t = np.asarray(t, dtype=float)
    if sigma <= 0.0 or t.shape[0] == 0:
        return np.zeros((t.shape[0], 3))
    step = float(np.clip(tau / 50.0, 1e-3, _RW_STEP_S))
    J = int(np.ceil(max(float(t.max()), 0.0) / step)) + 2
    z = _keyed_normals(seed, stream, J)
    phi = float(np.exp(-step / tau))
    w = z[1:] * (sigma * np.sqrt(1.0 - phi**2))
    x0 = z[0] * sigma
    grid = np.concatenate([x0[None], ar1_filter(w, phi, x0)])
    return _interp_grid(grid, step, t)


def random_walk_at(t: NDArray[np.float64], seed: int, stream: int, rw: float) -> NDArray[np.float64]:
    """(n, 3) random walk of ``rw`` per √s (1σ per axis), 0 at power-up, at times ``t`` (s since
    power-up) of the power-up ``seed``: exact on a 0.1 s grid, linear between."""
    t = np.asarray(t, dtype=float)
    if rw <= 0.0 or t.shape[0] == 0:
        return np.zeros((t.shape[0], 3))
    J = int(np.ceil(max(float(t.max()), 0.0) / _RW_STEP_S)) + 2
    z = _keyed_normals(seed, stream, J - 1) * (rw * np.sqrt(_RW_STEP_S))
    grid = np.concatenate([np.zeros((1, 3)), np.cumsum(z, axis=0)])
    return _interp_grid(grid, _RW_STEP_S, t)


@dataclass(frozen=True)
class BlockSpec:
    """Everything the physics needs.

    Attributes:
        site: the site, with the true azimuth of the reference axis.
        up_b: the true local vertical (up) in body axes.
        lab: the coefficient set stored in the block (what a host compensates with).
        true: the block's true coefficient set (lab + drift).
        noise: sensor noise.
        rate_hz: sample rate, Hz.
        vibrations, bumps: disturbances.
        dv_lsb, dth_lsb: count LSBs, m/s and rad (default: the shipped SINS-R1's).
        temperature_c: block temperature, °C, constant (when ``thermal`` is None).
        sway: the launcher's sway (None: the launcher stands still).
        thermal: the warm-up curve and temperature coefficients (None: ``temperature_c``, and no
            temperature effect).
        slews: commanded turns (a turntable or launcher moving the block between poses), in time order.
    """

    site: Site
    up_b: NDArray[np.float64]
    lab: CoefficientSet
    true: CoefficientSet
    noise: NoiseModel = field(default_factory=NoiseModel)
    rate_hz: float = 200.0
    vibrations: tuple[Vibration, ...] = ()
    bumps: tuple[Bump, ...] = ()
    dv_lsb: float = field(default_factory=_shipped_dv_lsb)
    dth_lsb: float = field(default_factory=_shipped_dth_lsb)
    temperature_c: float = 25.0
    sway: Sway | None = None
    thermal: Thermal | None = None
    slews: tuple[Slew, ...] = ()

    @property
    def dt(self) -> float:
        """Sample time, s."""
        return 1.0 / self.rate_hz

    @property
    def C_bt(self) -> NDArray[np.float64]:
        """True initial attitude, body → tangent."""
        return tangent_from_up_and_reference(self.up_b, self.site.reference_axis_b)


@dataclass(frozen=True)
class SimRecord:
    """A simulated power-up.

    Attributes:
        dt: sample time, s.
        start_s: time of the record's start since power-up, s.
        dv_counts, dth_counts: raw increment counts, int64, shape (n, 3).
        dv_lsb, dth_lsb: LSBs, m/s and rad.
        C_bt: true attitude at the start of each sample, shape (n, 3, 3) (constant unless a bump
            turns it or the launcher sways).
        turn_on: this power-up's turn-on biases (``f_b`` m/s², ``g_b`` rad/s).
        truth: the corrections a still-pose estimate should find: the additive terms that make the
            lab compensation of the still block's noise-free readings equal the truth (drift of
            biases, scale factors and misalignments as seen in this pose, plus the turn-on bias),
            in the pose at the end of the record without its sway (the launcher's rest pose).
        gm_accel, gm_gyro: the Gauss–Markov bias histories (m/s², rad/s), shape (n, 3) each.
        temperature_c: block temperature at each sample (its middle), °C, shape (n,).
        truth_end: what a perfect estimate referred to the END of the record finds: ``truth``
            plus the bias wander (Gauss–Markov and random walk) and the temperature's effect
            (bias and scale factor, as seen in this pose) at the last sample, in the same
            convention as ``truth`` (the correction to add).
        wander_accel, wander_gyro: the total time-varying bias at each sample (Gauss–Markov +
            random walk + temperature bias), m/s² and rad/s, shape (n, 3) each (the sensor adds it).
        C_rest: the launcher's rest pose at the end of the record (``C_bt`` without the sway, with
            the bumps' turns): the pose ``truth`` and ``truth_end`` are in.
    """

    dt: float
    start_s: float
    dv_counts: NDArray[np.int64]
    dth_counts: NDArray[np.int64]
    dv_lsb: float
    dth_lsb: float
    C_bt: NDArray[np.float64]
    turn_on: Corrections
    truth: Corrections
    gm_accel: NDArray[np.float64]
    gm_gyro: NDArray[np.float64]
    temperature_c: NDArray[np.float64]
    truth_end: Corrections
    wander_accel: NDArray[np.float64]
    wander_gyro: NDArray[np.float64]
    C_rest: NDArray[np.float64]

    @property
    def n(self) -> int:
        """Number of samples."""
        return self.dv_counts.shape[0]

    @property
    def dv_raw(self) -> NDArray[np.float64]:
        """Raw velocity increments, m/s."""
        return np.multiply(self.dv_counts, self.dv_lsb, dtype=np.float64)

    @property
    def dth_raw(self) -> NDArray[np.float64]:
        """Raw angle increments, rad."""
        return np.multiply(self.dth_counts, self.dth_lsb, dtype=np.float64)

    @property
    def time_us(self) -> NDArray[np.int64]:
        """Block time at the end of each sample, µs from power-up (not wrapped)."""
        return np.round((self.start_s + np.arange(1, self.n + 1) * self.dt) * 1e6).astype(np.int64)


def quantize_with_carry(x: NDArray[np.float64], lsb: float) -> NDArray[np.int64]:
    """Whole counts of increments ``x`` with the remainder carried to the next sample (ICD §1):
    the running sum of the counts never differs from the exact running sum by more than ½ LSB."""
    cum = np.floor(np.cumsum(x / lsb, axis=0) + 0.5)
    out = np.diff(cum, axis=0, prepend=np.zeros((1, *x.shape[1:])))
    return out.astype(np.int64)


def _gauss_markov(rng: np.random.Generator, n: int, dt: float, sigma: float, tau: float) -> NDArray[np.float64]:
    """(n, 3) first-order Gauss–Markov process of stationary 1σ ``sigma``, correlation time ``tau``
    (s), exact on the sample grid, drawn from ``rng`` (a record that is its own power-up)."""
    if sigma <= 0.0 or n == 0:
        return np.zeros((n, 3))
    phi = np.exp(-dt / tau)
    w = rng.standard_normal((n, 3)) * sigma * np.sqrt(1.0 - phi**2)
    x0 = rng.standard_normal(3) * sigma
    return ar1_filter(w, phi, x0)


def ar1_filter(
    w: NDArray[np.float64], phi: float, x_prev: NDArray[np.float64], block: int = 128
) -> NDArray[np.float64]:
    """``x[k] = phi·x[k-1] + w[k]`` along axis 0 from ``x[-1] = x_prev`` (what
    ``scipy.signal.lfilter([1], [1, -phi], w, zi=phi·x_prev)`` gives, without importing scipy):
    one matrix product per ``block`` samples, the powers of ``phi`` never above 1 (|phi| ≤ 1)."""
    w = np.asarray(w, dtype=float)
    n = w.shape[0]
    out = np.empty_like(w)
    if n == 0:
        return out
    L = min(block, n)
    k = np.arange(L)
    lag = k[:, None] - k[None, :]
    T = np.where(lag >= 0, float(phi) ** np.maximum(lag, 0), 0.0)  # lower-triangular phi^(k-j)
    powers = float(phi) ** (k + 1)
    x = np.asarray(x_prev, dtype=float)
    for s in range(0, n, L):
        m = min(L, n - s)
        out[s : s + m] = T[:m, :m] @ w[s : s + m] + np.multiply.outer(powers[:m], x)
        x = out[s + m - 1]
    return out


def _band_noise(
    rng: np.random.Generator, n: int, dt: float, band: tuple[float, float], rms: float
) -> NDArray[np.float64]:
    """Gaussian noise of RMS ``rms`` with a flat spectrum over ``band`` (Hz), clipped to 0.45/dt."""
    if n < 4 or rms <= 0:
        return np.zeros(n)
    lo, hi = band
    nyq = 0.45 / dt
    hi_c = min(hi, nyq)
    if hi_c <= lo:
        return np.zeros(n)
    spec = np.fft.rfft(rng.standard_normal(n))
    f = np.fft.rfftfreq(n, dt)
    spec[(f < lo) | (f > hi_c)] = 0.0
    x = np.fft.irfft(spec, n)
    s = x.std()
    # Keep the PSD level: only the part of the band below the clip survives.
    return x * (rms * np.sqrt((hi_c - lo) / (hi - lo)) / s) if s > 0 else x


def _window(n: int, dt: float, start_s: float, duration_s: float) -> slice:
    a = int(np.clip(round(start_s / dt), 0, n))
    b = int(np.clip(round((start_s + duration_s) / dt), 0, n))
    return slice(a, b)


def still_truth(
    spec: BlockSpec,
    C_bt: NDArray[np.float64],
    turn_on: Corrections,
    bias_a: NDArray[np.float64] | None = None,
    bias_g: NDArray[np.float64] | None = None,
    scale_a: NDArray[np.float64] | None = None,
    scale_g: NDArray[np.float64] | None = None,
) -> Corrections:
    """The corrections that make the lab compensation exact for the block still at ``C_bt``; with
    ``bias_*`` (m/s², rad/s) and ``scale_*`` (factors, per body axis) the sensor's momentary extra
    bias and scale (wander, temperature) as well."""
    dt = spec.dt
    site = spec.site
    DV = (C_bt.T @ np.array([0.0, 0.0, site.g]) * dt)[None]
    DTH = (C_bt.T @ site.w_ie_t() * dt)[None]
    DV_s = DV if scale_a is None else DV * scale_a
    DTH_s = DTH if scale_g is None else DTH * scale_g
    if bias_a is not None:
        DV_s = DV_s + bias_a * dt
    if bias_g is not None:
        DTH_s = DTH_s + bias_g * dt
    dv, dth = raw_from_true(DV_s, DTH_s, dt, spec.true, turn_on)
    f_b = (DV - compensate_accel(dv, dt, spec.lab)) / dt
    g_b = (DTH - compensate_gyro(dth, DV, dt, spec.lab)) / dt
    return Corrections(f_b[0], g_b[0])


def _bump_profiles(bump: Bump, t: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(turn angle θ(t) in rad, jolt acceleration a(t) in m/s²) of a bump at times ``t`` (s)."""
    tau = np.clip((t - bump.time_s) / bump.duration_s, 0.0, 1.0)
    theta = bump.rotation_rad * (tau - np.sin(2 * np.pi * tau) / (2 * np.pi))
    return theta, bump.peak_m_s2 * np.sin(2 * np.pi * tau)


def _bump_rotations(
    bumps: tuple[Bump, ...], t: NDArray[np.float64], slews: tuple[Slew, ...] = ()
) -> NDArray[np.float64]:
    """The bumps' permanent turns, then the commanded slews, at times ``t`` as unit quaternions
    (n, 4) (body frame, applied in time order: ``C = C0 · B(t)``)."""
    B = np.zeros((t.shape[0], 4))
    B[:, 0] = 1.0
    for bump in sorted(bumps, key=lambda b: b.time_s):
        if bump.rotation_rad != 0.0:
            theta, _ = _bump_profiles(bump, t)
            B = quat_normalize(quat_multiply(B, quat_from_rotvec(theta[:, None] * bump.rotation_axis_b)))
    for slew in slews:  # after the bumps' turns, as on the still path
        B = quat_normalize(quat_multiply(B, quat_from_rotvec(slew.angle(t)[:, None] * slew.axis_b)))
    return B


def simulate(
    spec: BlockSpec,
    duration_s: float,
    seed: int,
    turn_on: Corrections | None = None,
    start_s: float = 0.0,
    power_seed: int | None = None,
) -> SimRecord:
    """Simulate ``duration_s`` seconds of one power-up; the same seed gives the same counts.

    ``turn_on`` fixes the turn-on biases instead of drawing them, and ``start_s`` (s since power-up)
    places the record later in the power-up, so a long run can be simulated in chunks: bumps,
    vibration and the warm-up are scheduled in time since power-up, and the attitude carries every
    earlier turn. ``seed`` draws the white noise, the vibration and the turn-on bias of this
    record; ``power_seed`` is the power-up's, from which the continuous processes (sway gusts,
    bias wander) are drawn as functions of the time since power-up: chunks with the same
    ``power_seed`` join without a step, whatever their own ``seed`` (the virtual block passes
    one per power-up). Without it the record is a power-up of its own: the gusts and the random
    walk come from ``seed``'s keyed streams, the Gauss–Markov bias from ``seed``'s own stream on
    the sample grid (the same counts as before the wander became continuous: every seeded record
    of a scenario reads as it did).
    """
    if spec.site.azimuth_rad is None:
        raise ValueError("the simulator needs the true azimuth of the site")
    rng = np.random.default_rng(seed)
    pseed = seed if power_seed is None else power_seed
    dt = spec.dt
    n = round(duration_s / dt)
    noise = spec.noise
    site = spec.site
    C0 = spec.C_bt
    w_ie_t = site.w_ie_t()
    f_t = -gravity_t(site.g)  # specific force of a still block, tangent frame

    drawn = Corrections(rng.standard_normal(3) * noise.accel_turn_on, rng.standard_normal(3) * noise.gyro_turn_on)
    turn_on = drawn if turn_on is None else turn_on

    # Attitude history and kinematic increments; sample k spans [t_k, t_k + dt].
    t_k: NDArray[np.float64] = np.add(start_s, np.arange(n + 1) * dt, dtype=np.float64)
    t_mid = t_k[:-1] + 0.5 * dt
    accel_extra = np.zeros((n, 3))  # non-gravitational acceleration, body, m/s²
    for bump in spec.bumps:
        _, a = _bump_profiles(bump, t_mid)
        accel_extra += a[:, None] * bump.axis_b
    for vib in spec.vibrations:
        s = _window(n, dt, vib.start_s - start_s, vib.duration_s)
        if vib.axis_b is None:
            for axis in range(3):
                accel_extra[s, axis] += _band_noise(rng, s.stop - s.start, dt, vib.band_hz, vib.rms_m_s2)
        else:
            a = _band_noise(rng, s.stop - s.start, dt, vib.band_hz, vib.rms_m_s2)
            accel_extra[s] += a[:, None] * vib.axis_b

    sway = spec.sway
    if sway is not None and sway.active and n > 0:
        # Exact kinematics: the attitude at every sample boundary, the angle increment the exact
        # rotation between two of them (seen from inertial space: the tangent frame turns with
        # the Earth), the lever arm's velocity increment the exact difference of its velocity.
        q0 = quat_from_matrix(C0)
        th_k, thd_k = sway.rotation(t_k, pseed)
        q_k = quat_multiply(quat_from_rotvec(th_k), q0)
        if any(b.rotation_rad != 0.0 for b in spec.bumps) or spec.slews:
            q_k = quat_multiply(q_k, _bump_rotations(spec.bumps, t_k, spec.slews))
        q_w = quat_from_rotvec((w_ie_t * dt)[None])
        DTH = quat_to_rotvec(quat_multiply(quat_multiply(quat_conjugate(q_k[:-1]), q_w), q_k[1:]))
        C_all = quat_to_matrix(q_k)
        C = C_all[:-1]
        C_mid = 0.5 * (C_all[:-1] + C_all[1:])  # the attitude mid-sample, to (Δθ)²/8 ≈ 1e-12
        dv_lever_t = np.diff(sway.lever_velocity_t(t_k, pseed, (th_k, thd_k)), axis=0)
        DV = np.einsum("nji,nj->ni", C_mid, f_t * dt + dv_lever_t) + accel_extra * dt
        C_rest_end = C0 @ quat_to_matrix(_bump_rotations(spec.bumps, t_k[-2:-1], spec.slews))[0]
    else:
        dtheta_body = np.zeros((n, 3))  # body rotation relative to the Earth, rad per sample
        C = np.broadcast_to(C0, (n, 3, 3))
        for bump in sorted(spec.bumps, key=lambda b: b.time_s):
            if bump.rotation_rad != 0.0:
                theta, _ = _bump_profiles(bump, t_k)
                dtheta_body += np.diff(theta)[:, None] * bump.rotation_axis_b
                C = C @ rotation_matrix(theta[:-1, None] * bump.rotation_axis_b)
        for slew in spec.slews:  # after the bumps' turns: a bump's turn is composed before every slew
            theta = slew.angle(t_k)
            dtheta_body += np.diff(theta)[:, None] * slew.axis_b
            if theta[0] != 0.0 or theta[-1] != 0.0:
                C = C @ rotation_matrix(theta[:-1, None] * slew.axis_b)
        CT = np.swapaxes(C, 1, 2)
        DV = (CT @ f_t + accel_extra) * dt
        DTH = (CT @ w_ie_t) * dt + dtheta_body
        C_rest_end = C[-1] if n else C0

    # Sensor errors, in the compensated (SI) domain: temperature, bias wander, white noise.
    if power_seed is None:  # a record of its own: its Gauss–Markov bias from its own stream, as ever
        gm_a = _gauss_markov(rng, n, dt, noise.accel_bias_instability, noise.accel_bias_tau)
        gm_g = _gauss_markov(rng, n, dt, noise.gyro_bias_instability, noise.gyro_bias_tau)
    else:
        gm_a = gauss_markov_at(t_mid, pseed, _STREAM_GM_ACCEL, noise.accel_bias_instability, noise.accel_bias_tau)
        gm_g = gauss_markov_at(t_mid, pseed, _STREAM_GM_GYRO, noise.gyro_bias_instability, noise.gyro_bias_tau)
    wander_a = gm_a + random_walk_at(t_mid, pseed, _STREAM_RW_ACCEL, noise.accel_rrw)
    wander_g = gm_g + random_walk_at(t_mid, pseed, _STREAM_RW_GYRO, noise.gyro_rrw)
    th = spec.thermal
    if th is None:
        temperature = np.full(n, float(spec.temperature_c))
        scale_a = scale_g = np.ones((n, 3))
    else:
        temperature = th.temperature(t_mid, pseed)
        dT = (temperature - th.lab_c)[:, None]
        wander_a = wander_a + dT * th.accel_bias_tc
        wander_g = wander_g + dT * th.gyro_bias_tc
        scale_a = 1.0 + dT * th.accel_scale_tc
        scale_g = 1.0 + dT * th.gyro_scale_tc
        DV = DV * scale_a
        DTH = DTH * scale_g
    DV_sensed = DV + wander_a * dt + rng.standard_normal((n, 3)) * (noise.accel_vrw * np.sqrt(dt))
    DTH_sensed = DTH + wander_g * dt + rng.standard_normal((n, 3)) * (noise.gyro_arw * np.sqrt(dt))

    dv, dth = raw_from_true(DV_sensed, DTH_sensed, dt, spec.true, turn_on)
    truth = still_truth(spec, C_rest_end, turn_on)
    truth_end = (
        still_truth(spec, C_rest_end, turn_on, wander_a[-1], wander_g[-1], scale_a[-1], scale_g[-1]) if n else truth
    )
    return SimRecord(
        dt=dt,
        start_s=start_s,
        dv_counts=quantize_with_carry(dv, spec.dv_lsb),
        dth_counts=quantize_with_carry(dth, spec.dth_lsb),
        dv_lsb=spec.dv_lsb,
        dth_lsb=spec.dth_lsb,
        C_bt=C,
        turn_on=turn_on,
        truth=truth,
        gm_accel=gm_a,
        gm_gyro=gm_g,
        temperature_c=temperature,
        truth_end=truth_end,
        wander_accel=wander_a,
        wander_gyro=wander_g,
        C_rest=C_rest_end,
    )


def drifted(
    lab: CoefficientSet,
    accel_bias: NDArray[np.float64] | None = None,
    gyro_bias: NDArray[np.float64] | None = None,
    accel_scale_pos: NDArray[np.float64] | None = None,
    accel_scale_neg: NDArray[np.float64] | None = None,
    gyro_scale_pos: NDArray[np.float64] | None = None,
    gyro_scale_neg: NDArray[np.float64] | None = None,
) -> CoefficientSet:
    """``lab`` plus a drift: additive biases (m/s², rad/s) and relative scale-factor changes."""
    a, g = lab.accel, lab.gyro
    z = np.zeros(3)
    a = replace(
        a,
        bias=a.bias + (z if accel_bias is None else accel_bias),
        scale_pos=a.scale_pos * (1 + (z if accel_scale_pos is None else accel_scale_pos)),
        scale_neg=a.scale_neg * (1 + (z if accel_scale_neg is None else accel_scale_neg)),
    )
    g = replace(
        g,
        bias=g.bias + (z if gyro_bias is None else gyro_bias),
        scale_pos=g.scale_pos * (1 + (z if gyro_scale_pos is None else gyro_scale_pos)),
        scale_neg=g.scale_neg * (1 + (z if gyro_scale_neg is None else gyro_scale_neg)),
    )
    return CoefficientSet(a, g, lab.F)


@dataclass(frozen=True)
class Slew:
    """A commanded turn of the launcher or turntable: ``rotation_rad`` about the body axis
    ``axis_b`` (unit; the tangent-frame axis of the turn seen in the body before it, which a turn
    about it leaves fixed), starting at ``time_s`` with a trapezoidal rate profile: constant
    acceleration ``accel_rad_s2`` up to ``rate_rad_s``, cruise, the same deceleration to rest
    (a triangle when the turn is too short to reach the rate). Translational accelerations of the
    turn (lever arm) are not modelled: the block turns about its own centre.

    Attributes:
        time_s: start, s from power-up (negative: a turn made before this power-up).
        axis_b: body axis of the turn (unit vector).
        rotation_rad: the turn's angle, rad (signed about ``axis_b``).
        rate_rad_s: cruise rate, rad/s (> 0).
        accel_rad_s2: acceleration and deceleration, rad/s² (> 0).
    """

    time_s: float
    axis_b: NDArray[np.float64]
    rotation_rad: float
    rate_rad_s: float
    accel_rad_s2: float

    def _phases(self) -> tuple[float, float, float]:
        """(ramp time, cruise time, peak rate): s, s, rad/s."""
        a, angle = self.accel_rad_s2, abs(self.rotation_rad)
        peak = min(self.rate_rad_s, float(np.sqrt(angle * a)))
        ramp = peak / a
        cruise = (angle - peak * ramp) / peak if peak > 0 else 0.0
        return ramp, max(cruise, 0.0), peak

    @property
    def duration_s(self) -> float:
        """Length of the turn, s."""
        ramp, cruise, _ = self._phases()
        return 2 * ramp + cruise

    @property
    def end_s(self) -> float:
        """When the block is at rest again, s from power-up."""
        return self.time_s + self.duration_s

    def angle(self, t: NDArray[np.float64]) -> NDArray[np.float64]:
        """The angle turned by times ``t`` (s from power-up), rad: 0 before, exactly
        ``rotation_rad`` after (so the increments formed from it sum to the turn)."""
        ramp, cruise, peak = self._phases()
        a, total = self.accel_rad_s2, abs(self.rotation_rad)
        tau = np.clip(np.asarray(t, dtype=float) - self.time_s, 0.0, 2 * ramp + cruise)
        left = 2 * ramp + cruise - tau
        theta = np.where(
            tau < ramp,
            0.5 * a * tau**2,
            np.where(left < ramp, total - 0.5 * a * left**2, 0.5 * a * ramp**2 + peak * (tau - ramp)),
        )
        return np.sign(self.rotation_rad) * theta


def attitude_at(spec: BlockSpec, t_s: float) -> NDArray[np.float64]:
    """The block's true ``C_bt`` at ``t_s`` (s from power-up), every bump's and slew's turn up to
    then composed as :func:`simulate` composes them."""
    C = spec.C_bt
    t = np.array([t_s], dtype=float)
    for bump in sorted(spec.bumps, key=lambda b: b.time_s):
        if bump.rotation_rad != 0.0:
            C = C @ rotation_matrix(_bump_profiles(bump, t)[0][0] * bump.rotation_axis_b)
    for slew in spec.slews:
        C = C @ rotation_matrix(slew.angle(t)[0] * slew.axis_b)
    return np.asarray(C, dtype=np.float64)
