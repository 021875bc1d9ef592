"""Scenario files (TOML, ``profiles/scenarios/``) → simulator specs (site and coefficient files:
:mod:`sinsbench.files.site_file`, :mod:`sinsbench.files.coefficient_file`).

Files are for people, so they use people's units with the unit in the key (``_deg``, ``_ug``,
``_deg_h``, ``_ppm``); everything is converted to SI here. See ``profiles/scenarios/quiet.toml``
for a commented example of every key.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path

from sinsbench.core.coefficients import CoefficientSet
from sinsbench.core.units import DEG, DEG_PER_H, DEG_PER_SQRT_H, MG, PPM, UG, UG_PER_SQRT_HZ
from sinsbench.errors import ConfigError
from sinsbench.files.coefficient_file import load_coefficients
from sinsbench.files.device_profile import load_profile
from sinsbench.files.resources import find_profile
from sinsbench.files.site_file import read_site
from sinsbench.files.tomlcheck import Table, load_toml
from sinsbench.sim.physics import BlockSpec, Bump, NoiseModel, Sway, SwayMode, Thermal, Vibration, drifted

ARCMIN = DEG / 60.0
"""One minute of arc in rad (sway amplitudes in the files)."""
PER_SQRT_H = 1.0 / 60.0
"""``1/√h`` in ``1/√s``: a random walk per √h, per √s."""


@dataclass(frozen=True)
class Scenario:
    """A named simulated session.

    Attributes:
        name, description: for people.
        spec: the block physics.
        seed: random seed of the power-up.
        duration_s: length of the record, s.
        align_seconds: alignment window at the start, s.
        motion: overrides of the profile's motion limits for a session on this scenario (SI keys
            of :class:`~sinsbench.files.device_profile.ReviewLimits`): a vibration test is not a bump.
    """

    name: str
    description: str
    spec: BlockSpec
    seed: int
    duration_s: float
    align_seconds: float
    motion: dict[str, float] = field(default_factory=dict)


def _read_noise(t: Table | None) -> NoiseModel:
    if t is None:
        return NoiseModel()
    nm = NoiseModel(
        accel_vrw=t.number("accel_vrw_ug_per_sqrt_hz", 0.0, lo=0, hi=1e4, unit="µg/√Hz") * UG_PER_SQRT_HZ,
        gyro_arw=t.number("gyro_arw_deg_per_sqrt_h", 0.0, lo=0, hi=10, unit="°/√h") * DEG_PER_SQRT_H,
        accel_bias_instability=t.number("accel_bias_instability_ug", 0.0, lo=0, hi=1e4, unit="µg") * UG,
        accel_bias_tau=t.number("accel_bias_tau_s", 300.0, lo=1e-3, hi=1e7, unit="s"),
        gyro_bias_instability=t.number("gyro_bias_instability_deg_h", 0.0, lo=0, hi=100, unit="°/h") * DEG_PER_H,
        gyro_bias_tau=t.number("gyro_bias_tau_s", 300.0, lo=1e-3, hi=1e7, unit="s"),
        accel_turn_on=t.number("accel_turn_on_ug", 0.0, lo=0, hi=1e4, unit="µg") * UG,
        gyro_turn_on=t.number("gyro_turn_on_deg_h", 0.0, lo=0, hi=100, unit="°/h") * DEG_PER_H,
        accel_rrw=t.number("accel_rrw_ug_per_sqrt_h", 0.0, lo=0, hi=1e5, unit="µg/√h") * UG * PER_SQRT_H,
        gyro_rrw=t.number("gyro_rrw_deg_h_per_sqrt_h", 0.0, lo=0, hi=100, unit="°/h/√h") * DEG_PER_H * PER_SQRT_H,
    )
    t.finish()
    return nm


def _read_drift(t: Table | None, lab: CoefficientSet) -> CoefficientSet:
    if t is None:
        return lab
    z = [0.0, 0.0, 0.0]
    true = drifted(
        lab,
        accel_bias=t.vector("accel_bias_ug", 3, z, lo=-5e4, hi=5e4, unit="µg") * UG,
        gyro_bias=t.vector("gyro_bias_deg_h", 3, z, lo=-200, hi=200, unit="°/h") * DEG_PER_H,
        accel_scale_pos=t.vector("accel_scale_pos_ppm", 3, z, lo=-5e4, hi=5e4, unit="ppm") * PPM,
        accel_scale_neg=t.vector("accel_scale_neg_ppm", 3, z, lo=-5e4, hi=5e4, unit="ppm") * PPM,
        gyro_scale_pos=t.vector("gyro_scale_pos_ppm", 3, z, lo=-5e4, hi=5e4, unit="ppm") * PPM,
        gyro_scale_neg=t.vector("gyro_scale_neg_ppm", 3, z, lo=-5e4, hi=5e4, unit="ppm") * PPM,
    )
    t.finish()
    return true


def _read_stored(t: Table | None, lab: CoefficientSet) -> CoefficientSet:
    if t is None:
        return lab
    fa = t.vector("accel_bias_factor", 3, [1.0, 1.0, 1.0], lo=-10, hi=10)
    fg = t.vector("gyro_bias_factor", 3, [1.0, 1.0, 1.0], lo=-10, hi=10)
    t.finish()
    return CoefficientSet(
        replace(lab.accel, bias=lab.accel.bias * fa), replace(lab.gyro, bias=lab.gyro.bias * fg), lab.F
    )


def _read_vibration(t: Table) -> Vibration:
    band = t.vector("band_hz", 2, lo=0.0, hi=1e4, unit="Hz")
    if band[1] <= band[0]:
        raise ConfigError(f"{t.source}: key '{t.path}band_hz' must be [low, high] with low < high, got {list(band)}")
    all_axes = t.has("axis") and t.data["axis"] == "all"
    if all_axes:
        t.used.add("axis")
    v = Vibration(
        axis_b=None if all_axes else t.axis("axis"),
        psd_g2_per_hz=t.number("psd_g2_per_hz", lo=0.0, hi=10.0, unit="g²/Hz"),
        band_hz=(float(band[0]), float(band[1])),
        start_s=t.number("start_s", lo=0.0, unit="s"),
        duration_s=t.number("duration_s", lo=0.0, unit="s"),
    )
    t.finish()
    return v


def _read_bump(t: Table) -> Bump:
    b = Bump(
        time_s=t.number("time_s", lo=0.0, unit="s"),
        axis_b=t.axis("axis"),
        peak_m_s2=t.number("peak_m_s2", lo=0.0, hi=1e3, unit="m/s²"),
        duration_s=t.number("duration_s", lo=1e-3, hi=10.0, unit="s"),
        rotation_rad=t.number("rotation_deg", 0.0, lo=-90, hi=90, unit="°") * DEG,
        rotation_axis_b=t.axis("rotation_axis", "+Z"),
    )
    t.finish()
    return b


def _read_sway(t: Table | None) -> Sway | None:
    """``[sway]`` with its ``[[sway.mode]]`` tables: the launcher's sway (arcmin, Hz, m)."""
    if t is None:
        return None
    modes = []
    for m in t.tables("mode"):
        axis = m.axis("axis")
        if abs(axis[2]) > 1e-9:
            raise ConfigError(
                f"{m.source}: key '{m.path}axis' must be horizontal in the tangent frame "
                f"(\"+X\", \"+Y\" or [x, y, 0]: the sway turns about a horizontal axis), got {list(axis)}"
            )
        modes.append(
            SwayMode(
                axis_t=axis,
                amplitude_rad=m.number("amplitude_arcmin", lo=0.0, hi=600.0, unit="arcmin") * ARCMIN,
                freq_hz=m.number("freq_hz", lo=1e-3, hi=100.0, unit="Hz"),
                phase_rad=m.number("phase_deg", 0.0, lo=-360.0, hi=360.0, unit="°") * DEG,
            )
        )
        m.finish()
    band = t.vector("gust_band_hz", 2, [0.1, 1.0], lo=1e-3, hi=100.0, unit="Hz")
    if band[1] <= band[0]:
        raise ConfigError(
            f"{t.source}: key '{t.path}gust_band_hz' must be [low, high] with low < high, got {list(band)}"
        )
    sway = Sway(
        modes=tuple(modes),
        gust_rms_rad=t.number("gust_rms_arcmin", 0.0, lo=0.0, hi=600.0, unit="arcmin") * ARCMIN,
        gust_band_hz=(float(band[0]), float(band[1])),
        lever_arm_m=t.number("lever_arm_m", 0.0, lo=0.0, hi=200.0, unit="m"),
    )
    t.finish()
    return sway


def _read_thermal(t: Table | None) -> Thermal | None:
    """``[thermal]``: the warm-up curve (°C, s) and the temperature coefficients (per °C)."""
    if t is None:
        return None
    z = [0.0, 0.0, 0.0]
    th = Thermal(
        start_c=t.number("start_c", lo=-60.0, hi=120.0, unit="°C"),
        end_c=t.number("end_c", lo=-60.0, hi=120.0, unit="°C"),
        tau_s=t.number("tau_s", lo=1.0, hi=1e6, unit="s"),
        lab_c=t.number("lab_c", 25.0, lo=-60.0, hi=120.0, unit="°C"),
        accel_bias_tc=t.vector("accel_bias_tc_ug_per_c", 3, z, lo=-1e4, hi=1e4, unit="µg/°C") * UG,
        gyro_bias_tc=t.vector("gyro_bias_tc_deg_h_per_c", 3, z, lo=-100, hi=100, unit="°/h/°C") * DEG_PER_H,
        accel_scale_tc=t.vector("accel_scale_tc_ppm_per_c", 3, z, lo=-1e4, hi=1e4, unit="ppm/°C") * PPM,
        gyro_scale_tc=t.vector("gyro_scale_tc_ppm_per_c", 3, z, lo=-1e4, hi=1e4, unit="ppm/°C") * PPM,
        fluctuation_c=t.number("fluctuation_c", 0.0, lo=0.0, hi=20.0, unit="°C"),
        fluctuation_tau_s=t.number("fluctuation_tau_s", 60.0, lo=1.0, hi=1e6, unit="s"),
    )
    t.finish()
    return th


def load_scenario(name_or_path: str | Path) -> Scenario:
    """A scenario by shipped name (``quiet``, ``paper-test-2``, …) or by path."""
    p = find_profile("scenarios", str(name_or_path))
    t = Table(load_toml(p), str(p))
    name = t.string("name", p.stem)
    description = t.string("description", "")
    seed = t.integer("seed", 1, lo=0)
    device = load_profile()  # a scenario simulates the shipped SINS-R1
    rate = t.integer("rate_hz", device.default_rate_hz)
    if rate not in device.rates_hz:
        raise ConfigError(
            f"{p}: key 'rate_hz' = {rate} is not a {device.name} rate "
            f"(one of {', '.join(map(str, device.rates_hz))} Hz)"
        )
    duration = t.number("duration_s", 240.0, lo=1.0, hi=3600.0, unit="s")
    align_s = t.number("align_s", 60.0, lo=1.0, hi=duration, unit="s")
    coeffs_name = t.string("coefficients", "sins-r1-lab")
    try:
        beside = p.parent / coeffs_name  # a file next to the scenario, else a shipped name
        lab = load_coefficients(beside if beside.suffix == ".toml" and beside.exists() else coeffs_name)
    except FileNotFoundError as exc:
        raise ConfigError(f"{p}: key 'coefficients': {exc}") from None
    site_t = t.table("site")
    assert site_t is not None
    site = read_site(site_t)
    site_t.finish()
    if site.azimuth_rad is None:
        raise ConfigError(f"{p}: key 'site.azimuth_deg' is missing: a simulated block needs its true azimuth")
    att = t.table("attitude")
    assert att is not None
    up_b = att.axis("up")
    att.finish()
    true = _read_drift(t.table("drift", required=False), lab)
    stored = _read_stored(t.table("stored", required=False), lab)
    noise = _read_noise(t.table("noise", required=False))
    vibrations = tuple(_read_vibration(v) for v in t.tables("vibration"))
    motion = _read_session(t.table("session", required=False))
    bumps = tuple(_read_bump(b) for b in t.tables("bump"))
    sway = _read_sway(t.table("sway", required=False))
    thermal = _read_thermal(t.table("thermal", required=False))
    temperature = t.number("temperature_c", 25.0, lo=-60.0, hi=120.0, unit="°C")
    if thermal is not None and t.has("temperature_c"):
        raise ConfigError(f"{p}: key 'temperature_c' and table [thermal] both set the temperature: give one")
    t.finish()
    try:
        spec = BlockSpec(
            site,
            up_b,
            stored,
            true,
            noise,
            float(rate),
            vibrations,
            bumps,
            device.dv_lsb,
            device.dth_lsb,
            temperature_c=temperature,
            sway=sway,
            thermal=thermal,
        )
        _ = spec.C_bt
    except ValueError as exc:
        raise ConfigError(f"{p}: {exc}") from None
    return Scenario(name, description, spec, seed, duration, align_s, motion)


def _read_session(t: Table | None) -> dict[str, float]:
    """``[session]``: motion limits for a session on this scenario (mg, °/s, m/s²)."""
    if t is None:
        return {}
    out = {}
    if t.has("motion_accel_mg"):
        out["motion_accel"] = t.number("motion_accel_mg", lo=0.0, unit="mg") * MG
    if t.has("motion_rate_deg_s"):
        out["motion_rate"] = t.number("motion_rate_deg_s", lo=0.0, unit="°/s") * DEG
    if t.has("motion_scatter_m_s2"):
        out["motion_scatter"] = t.number("motion_scatter_m_s2", lo=0.0, unit="m/s²")
    t.finish()
    return out


def known_scenarios() -> list[str]:
    """Names of the shipped scenarios."""
    from sinsbench.files.resources import list_profiles

    return [f.stem for f in list_profiles("scenarios")]
