"""What the simulated block is subjected to beyond gravity and Earth rate (docs/method.md §7, the
simulated pad): sensor noise (:class:`NoiseModel`), vibration, bumps, the launcher's sway
(:class:`SwayMode`, :class:`Sway`), the warm-up and temperature coefficients (:class:`Thermal`)
and commanded turns (:class:`Slew`)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from sinsbench.core.attitude import (
    rodrigues_coefficients,
)
from sinsbench.core.units import G0
from sinsbench.sim.processes import _STREAM_GUST, _STREAM_TEMPERATURE, gauss_markov_at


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


def _bump_profiles(bump: Bump, t: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(turn angle θ(t) in rad, jolt acceleration a(t) in m/s²) of a bump at times ``t`` (s)."""
    tau = np.clip((t - bump.time_s) / bump.duration_s, 0.0, 1.0)
    theta = bump.rotation_rad * (tau - np.sin(2 * np.pi * tau) / (2 * np.pi))
    return theta, bump.peak_m_s2 * np.sin(2 * np.pi * tau)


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
