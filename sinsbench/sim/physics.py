"""The simulated block's physics (docs/method.md §7, the simulated pad): what a SINS-R1 standing on
its launcher reads, in raw counts (:func:`simulate`: the kinematics, swaying or standing, the
sensor's wander and temperature, white noise, the exact inverse of the error model with the true
coefficients, quantization with carry), the block's description (:class:`BlockSpec`), the
record with its truth (:class:`SimRecord`, :func:`still_truth`), a drifted coefficient set
(:func:`drifted`) and the attitude at a time (:func:`attitude_at`); the disturbances are in
:mod:`.disturbances`, the random processes in :mod:`.processes`."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import NamedTuple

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
    rotation_matrix,
    tangent_from_up_and_reference,
)
from sinsbench.core.coefficients import CoefficientSet, Corrections
from sinsbench.core.earth import gravity_t
from sinsbench.core.error_model import compensate_accel, compensate_gyro, raw_from_true
from sinsbench.core.site import Site
from sinsbench.sim.disturbances import Bump, NoiseModel, Slew, Sway, SwayMode, Thermal, Vibration, _bump_profiles
from sinsbench.sim.processes import (
    _STREAM_GM_ACCEL,
    _STREAM_GM_GYRO,
    _STREAM_RW_ACCEL,
    _STREAM_RW_GYRO,
    _band_noise,
    _gauss_markov,
    gauss_markov_at,
    random_walk_at,
)

__all__ = [
    "BlockSpec", "Bump", "NoiseModel", "SimRecord", "Slew", "Sway", "SwayMode", "Thermal", "Vibration", "attitude_at",
    "drifted", "gauss_markov_at", "quantize_with_carry", "random_walk_at", "simulate", "still_truth",
]  # fmt: skip
"""What the simulator offers by this module (the disturbances and processes are re-exported)."""


def _shipped_dv_lsb() -> float:
    """The shipped SINS-R1's velocity increment LSB, m/s (its EDS, 0x2000 sub 2)."""
    from sinsbench.files.device_profile import load_profile

    return load_profile().dv_lsb


def _shipped_dth_lsb() -> float:
    """The shipped SINS-R1's angle increment LSB, rad (its EDS, 0x2000 sub 3)."""
    from sinsbench.files.device_profile import load_profile

    return load_profile().dth_lsb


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


class _Kinematics(NamedTuple):
    """The error-free increments of a record (compensated SI domain, body axes) and its attitudes."""

    DV: NDArray[np.float64]
    """Velocity increments, m/s, shape (n, 3)."""
    DTH: NDArray[np.float64]
    """Angle increments, rad, shape (n, 3)."""
    C: NDArray[np.float64]
    """True ``C_bt`` at the start of each sample, shape (n, 3, 3)."""
    C_rest_end: NDArray[np.float64]
    """The launcher's rest pose (no sway) at the end of the record."""


class _SensorErrors(NamedTuple):
    """What the sensor adds to the kinematics (SI): bias wander and temperature."""

    gm_a: NDArray[np.float64]
    gm_g: NDArray[np.float64]
    wander_a: NDArray[np.float64]
    wander_g: NDArray[np.float64]
    temperature: NDArray[np.float64]
    scale_a: NDArray[np.float64]
    scale_g: NDArray[np.float64]


def _extra_acceleration(
    spec: BlockSpec, rng: np.random.Generator, n: int, t_mid: NDArray[np.float64], start_s: float
) -> NDArray[np.float64]:
    """The non-gravitational acceleration, body axes, m/s², shape (n, 3): the bumps' jolts and the
    vibrations (drawn from ``rng`` in the order of ``spec.vibrations``)."""
    dt = spec.dt
    accel_extra = np.zeros((n, 3))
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
    return accel_extra


def _swaying(
    spec: BlockSpec, sway: Sway, t_k: NDArray[np.float64], pseed: int, accel_extra: NDArray[np.float64]
) -> _Kinematics:
    """Exact kinematics of a swaying launcher: the attitude at every sample boundary, the angle
    increment the exact rotation between two of them (seen from inertial space: the tangent frame
    turns with the Earth), the lever arm's velocity increment the exact difference of its velocity."""
    dt = spec.dt
    C0 = spec.C_bt
    q0 = quat_from_matrix(C0)
    th_k, thd_k = sway.rotation(t_k, pseed)
    q_k = quat_multiply(quat_from_rotvec(th_k), q0)
    if any(b.rotation_rad != 0.0 for b in spec.bumps) or spec.slews:
        q_k = quat_multiply(q_k, _bump_rotations(spec.bumps, t_k, spec.slews))
    q_w = quat_from_rotvec((spec.site.w_ie_t() * dt)[None])
    DTH = quat_to_rotvec(quat_multiply(quat_multiply(quat_conjugate(q_k[:-1]), q_w), q_k[1:]))
    C_all = quat_to_matrix(q_k)
    C_mid = 0.5 * (C_all[:-1] + C_all[1:])  # the attitude mid-sample, to (Δθ)²/8 ≈ 1e-12
    dv_lever_t = np.diff(sway.lever_velocity_t(t_k, pseed, (th_k, thd_k)), axis=0)
    f_t = -gravity_t(spec.site.g)
    DV = np.einsum("nji,nj->ni", C_mid, f_t * dt + dv_lever_t) + accel_extra * dt
    C_rest_end = C0 @ quat_to_matrix(_bump_rotations(spec.bumps, t_k[-2:-1], spec.slews))[0]
    return _Kinematics(DV, DTH, C_all[:-1], C_rest_end)


def _standing(spec: BlockSpec, t_k: NDArray[np.float64], accel_extra: NDArray[np.float64]) -> _Kinematics:
    """Kinematics of a launcher that does not sway: gravity and Earth rate through the attitude, the
    bumps' turns and then the slews composed in the body frame."""
    dt = spec.dt
    n = t_k.shape[0] - 1
    C0 = spec.C_bt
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
    DV = (CT @ -gravity_t(spec.site.g) + accel_extra) * dt
    DTH = (CT @ spec.site.w_ie_t()) * dt + dtheta_body
    return _Kinematics(DV, DTH, C, C[-1] if n else C0)


def _sensor_errors(
    spec: BlockSpec, rng: np.random.Generator, t_mid: NDArray[np.float64], pseed: int, own_power_up: bool
) -> _SensorErrors:
    """The bias wander (Gauss–Markov and random walk) and the temperature's effect at the samples'
    middles ``t_mid``. ``own_power_up``: the record is a power-up of its own, its Gauss–Markov bias
    drawn from ``rng`` on the sample grid (as every seeded record of a scenario always read);
    otherwise from the power-up's keyed streams."""
    noise, dt, n = spec.noise, spec.dt, t_mid.shape[0]
    if own_power_up:
        gm_a = _gauss_markov(rng, n, dt, noise.accel_bias_instability, noise.accel_bias_tau)
        gm_g = _gauss_markov(rng, n, dt, noise.gyro_bias_instability, noise.gyro_bias_tau)
    else:
        gm_a = gauss_markov_at(t_mid, pseed, _STREAM_GM_ACCEL, noise.accel_bias_instability, noise.accel_bias_tau)
        gm_g = gauss_markov_at(t_mid, pseed, _STREAM_GM_GYRO, noise.gyro_bias_instability, noise.gyro_bias_tau)
    wander_a = gm_a + random_walk_at(t_mid, pseed, _STREAM_RW_ACCEL, noise.accel_rrw)
    wander_g = gm_g + random_walk_at(t_mid, pseed, _STREAM_RW_GYRO, noise.gyro_rrw)
    th = spec.thermal
    if th is None:
        ones = np.ones((n, 3))
        return _SensorErrors(gm_a, gm_g, wander_a, wander_g, np.full(n, float(spec.temperature_c)), ones, ones)
    temperature = th.temperature(t_mid, pseed)
    dT = (temperature - th.lab_c)[:, None]
    return _SensorErrors(
        gm_a,
        gm_g,
        wander_a + dT * th.accel_bias_tc,
        wander_g + dT * th.gyro_bias_tc,
        temperature,
        1.0 + dT * th.accel_scale_tc,
        1.0 + dT * th.gyro_scale_tc,
    )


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
    the sample grid.

    The steps: the turn-on bias, the disturbances' acceleration, the kinematics (swaying or
    standing), the sensor's wander and temperature, white noise, the inverse of the error model
    with the true coefficients, and quantization with carry.
    """
    if spec.site.azimuth_rad is None:
        raise ValueError("the simulator needs the true azimuth of the site")
    rng = np.random.default_rng(seed)  # its draws, in order: turn-on, vibration, (Gauss–Markov), white noise
    pseed = seed if power_seed is None else power_seed
    dt = spec.dt
    n = round(duration_s / dt)
    noise = spec.noise
    drawn = Corrections(rng.standard_normal(3) * noise.accel_turn_on, rng.standard_normal(3) * noise.gyro_turn_on)
    turn_on = drawn if turn_on is None else turn_on

    t_k: NDArray[np.float64] = np.add(start_s, np.arange(n + 1) * dt, dtype=np.float64)  # sample k: [t_k, t_k+1]
    t_mid = t_k[:-1] + 0.5 * dt
    accel_extra = _extra_acceleration(spec, rng, n, t_mid, start_s)
    sway = spec.sway
    if sway is not None and sway.active and n > 0:
        kin = _swaying(spec, sway, t_k, pseed, accel_extra)
    else:
        kin = _standing(spec, t_k, accel_extra)
    err = _sensor_errors(spec, rng, t_mid, pseed, power_seed is None)
    DV, DTH = kin.DV, kin.DTH
    if spec.thermal is not None:
        DV, DTH = DV * err.scale_a, DTH * err.scale_g
    DV_sensed = DV + err.wander_a * dt + rng.standard_normal((n, 3)) * (noise.accel_vrw * np.sqrt(dt))
    DTH_sensed = DTH + err.wander_g * dt + rng.standard_normal((n, 3)) * (noise.gyro_arw * np.sqrt(dt))

    dv, dth = raw_from_true(DV_sensed, DTH_sensed, dt, spec.true, turn_on)
    C_rest = kin.C_rest_end
    truth = still_truth(spec, C_rest, turn_on)
    end = (err.wander_a[-1], err.wander_g[-1], err.scale_a[-1], err.scale_g[-1]) if n else None
    truth_end = still_truth(spec, C_rest, turn_on, *end) if end is not None else truth
    return SimRecord(
        dt=dt,
        start_s=start_s,
        dv_counts=quantize_with_carry(dv, spec.dv_lsb),
        dth_counts=quantize_with_carry(dth, spec.dth_lsb),
        dv_lsb=spec.dv_lsb,
        dth_lsb=spec.dth_lsb,
        C_bt=kin.C,
        turn_on=turn_on,
        truth=truth,
        gm_accel=err.gm_a,
        gm_gyro=err.gm_g,
        temperature_c=err.temperature,
        truth_end=truth_end,
        wander_accel=err.wander_a,
        wander_gyro=err.wander_g,
        C_rest=C_rest,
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
