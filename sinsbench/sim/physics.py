"""The simulated block's physics: what a SINS-R1 standing on its launcher reads, in raw counts.

Given the site, the block's true attitude, the coefficient set stored in it (``lab``) and its
*true* coefficient set (the lab set after drift), :func:`simulate` produces the raw increment
counts the real block would stream (ICD §1): Earth rate and gravity through the true attitude,
white noise (velocity and angle random walk), bias instability (first-order Gauss–Markov), a
turn-on bias drawn per power-up, random vibration along a body axis from a flat PSD band, bumps
(a translational jolt and an optional permanent turn), the exact inverse of the error model with
the true coefficients, and quantization with carry. Everything is vectorised over samples and
deterministic for a given seed.

Simplifications (the increments are formed per sample from rates at the sample, no coning or
sculling; vibration is generated at the sample rate and band-limited below 0.45 × the sample
rate, so its rectification through unequal ``S+``/``S-`` happens per sample) are the simulator's,
not the block's.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import NDArray

from sinsbench.core.attitude import rotation_matrix, tangent_from_up_and_reference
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
    """

    accel_vrw: float = 0.0
    gyro_arw: float = 0.0
    accel_bias_instability: float = 0.0
    accel_bias_tau: float = 300.0
    gyro_bias_instability: float = 0.0
    gyro_bias_tau: float = 300.0
    accel_turn_on: float = 0.0
    gyro_turn_on: float = 0.0


@dataclass(frozen=True)
class Vibration:
    """Random vibration along one body axis: flat acceleration PSD over a band.

    Attributes:
        axis_b: body direction of the vibration (unit vector).
        psd_g2_per_hz: one-sided acceleration PSD, g²/Hz.
        band_hz: (low, high) edges of the band, Hz.
        start_s, duration_s: when it acts, s from power-up.
    """

    axis_b: NDArray[np.float64]
    psd_g2_per_hz: float
    band_hz: tuple[float, float]
    start_s: float
    duration_s: float

    @property
    def rms_m_s2(self) -> float:
        """RMS acceleration of the band, m/s² (before clipping to the sample rate's band)."""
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
        temperature_c: block temperature, °C.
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
        C_bt: true attitude at each sample, shape (n, 3, 3) (constant unless a bump turns it).
        turn_on: this power-up's turn-on biases (``f_b`` m/s², ``g_b`` rad/s).
        truth: the corrections a still-pose estimate should find: the additive terms that make the
            lab compensation of the still block's noise-free readings equal the truth (drift of
            biases, scale factors and misalignments as seen in this pose, plus the turn-on bias).
        gm_bias: the Gauss–Markov bias histories (m/s², rad/s), shape (n, 3) each.
        temperature_c: block temperature, °C.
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
    temperature_c: float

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
    """(n, 3) first-order Gauss–Markov process of stationary 1σ ``sigma``, correlation time ``tau`` (s)."""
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


def still_truth(spec: BlockSpec, C_bt: NDArray[np.float64], turn_on: Corrections) -> Corrections:
    """The corrections that make the lab compensation exact for the block still at ``C_bt``."""
    dt = spec.dt
    site = spec.site
    DV = (C_bt.T @ np.array([0.0, 0.0, site.g]) * dt)[None]
    DTH = (C_bt.T @ site.w_ie_t() * dt)[None]
    dv, dth = raw_from_true(DV, DTH, dt, spec.true, turn_on)
    f_b = (DV - compensate_accel(dv, dt, spec.lab)) / dt
    g_b = (DTH - compensate_gyro(dth, DV, dt, spec.lab)) / dt
    return Corrections(f_b[0], g_b[0])


def _bump_profiles(bump: Bump, t: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(turn angle θ(t) in rad, jolt acceleration a(t) in m/s²) of a bump at times ``t`` (s)."""
    tau = np.clip((t - bump.time_s) / bump.duration_s, 0.0, 1.0)
    theta = bump.rotation_rad * (tau - np.sin(2 * np.pi * tau) / (2 * np.pi))
    return theta, bump.peak_m_s2 * np.sin(2 * np.pi * tau)


def simulate(
    spec: BlockSpec, duration_s: float, seed: int, turn_on: Corrections | None = None, start_s: float = 0.0
) -> SimRecord:
    """Simulate ``duration_s`` seconds of one power-up; the same seed gives the same counts.

    ``turn_on`` fixes the turn-on biases instead of drawing them, and ``start_s`` (s since power-up)
    places the record later in the power-up, so a long run can be simulated in chunks: bumps and
    vibration are scheduled in time since power-up, and the attitude carries every earlier turn.
    """
    if spec.site.azimuth_rad is None:
        raise ValueError("the simulator needs the true azimuth of the site")
    rng = np.random.default_rng(seed)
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
    dtheta_body = np.zeros((n, 3))  # body rotation relative to the Earth, rad per sample
    accel_extra = np.zeros((n, 3))  # non-gravitational acceleration, body, m/s²
    C = np.broadcast_to(C0, (n, 3, 3))
    for bump in sorted(spec.bumps, key=lambda b: b.time_s):
        _, a = _bump_profiles(bump, t_mid)
        accel_extra += a[:, None] * bump.axis_b
        if bump.rotation_rad != 0.0:
            theta, _ = _bump_profiles(bump, t_k)
            dtheta_body += np.diff(theta)[:, None] * bump.rotation_axis_b
            C = C @ rotation_matrix(theta[:-1, None] * bump.rotation_axis_b)
    for slew in spec.slews:  # after the bumps' turns: a bump's turn is composed before every slew
        theta = slew.angle(t_k)
        dtheta_body += np.diff(theta)[:, None] * slew.axis_b
        if theta[0] != 0.0 or theta[-1] != 0.0:
            C = C @ rotation_matrix(theta[:-1, None] * slew.axis_b)
    for vib in spec.vibrations:
        s = _window(n, dt, vib.start_s - start_s, vib.duration_s)
        a = _band_noise(rng, s.stop - s.start, dt, vib.band_hz, vib.rms_m_s2)
        accel_extra[s] += a[:, None] * vib.axis_b

    CT = np.swapaxes(C, 1, 2)
    DV = (CT @ f_t + accel_extra) * dt
    DTH = (CT @ w_ie_t) * dt + dtheta_body

    # Sensor noise, in the compensated (SI) domain.
    gm_a = _gauss_markov(rng, n, dt, noise.accel_bias_instability, noise.accel_bias_tau)
    gm_g = _gauss_markov(rng, n, dt, noise.gyro_bias_instability, noise.gyro_bias_tau)
    DV_sensed = DV + gm_a * dt + rng.standard_normal((n, 3)) * (noise.accel_vrw * np.sqrt(dt))
    DTH_sensed = DTH + gm_g * dt + rng.standard_normal((n, 3)) * (noise.gyro_arw * np.sqrt(dt))

    dv, dth = raw_from_true(DV_sensed, DTH_sensed, dt, spec.true, turn_on)
    return SimRecord(
        dt=dt,
        start_s=start_s,
        dv_counts=quantize_with_carry(dv, spec.dv_lsb),
        dth_counts=quantize_with_carry(dth, spec.dth_lsb),
        dv_lsb=spec.dv_lsb,
        dth_lsb=spec.dth_lsb,
        C_bt=C,
        turn_on=turn_on,
        truth=still_truth(spec, C[-1] if n else C0, turn_on),
        gm_accel=gm_a,
        gm_gyro=gm_g,
        temperature_c=spec.temperature_c,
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
