"""Device profiles (``profiles/*.toml``): what a make of block is, how its links are set, where
its coefficients live. A missing or malformed key is refused with an error naming file and key.

With its EDS a profile is the one source of the device's facts (everything else reads them):

* from the EDS (:mod:`sinsbench.protocol.od`): the dictionary, the write-check ranges
  (:attr:`DeviceProfile.ranges`), the LSBs and the default rate (0x2000's defaults), the
  heartbeat default (0x1017), the identity a virtual block reports (0x1008, 0x1018), the TPDO
  mapping, the bit rates;
* from the profile: the indices of the objects (``[objects]``, :class:`~sinsbench.protocol.od.ObjectMap`,
  each checked to be in the EDS with the subs the code uses), the rates the block accepts, the
  pre-operational-only entries, the link settings, the review, and ``device_name``: what the
  host expects 0x1008 to read (a profile that expects another name than its EDS's reaches the
  block and is told "wrong device", exit 8);
* in both, checked against each other at load (the EDS is the source; a profile that says
  otherwise is refused naming the file, the key and the EDS): ``sampling.dv_lsb_m_s``,
  ``sampling.dth_lsb_rad``, ``sampling.default_rate_hz``, ``canopen.heartbeat_ms``,
  ``canopen.bitrate``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from sinsbench.core.allan import NoiseSpec, WanderSpec
from sinsbench.core.coefficients import ACCEL_SUBS, GYRO_SUBS, Ranges
from sinsbench.core.review_limits import HistoryLimits, ReviewLimits, TemperatureLimits
from sinsbench.core.units import DEG, DEG_PER_H, DEG_PER_SQRT_H, G0, MG, UG, UG_PER_SQRT_HZ
from sinsbench.files.eds import load_od
from sinsbench.files.plan_file import read_mount
from sinsbench.files.resources import profiles_dir
from sinsbench.files.tomlcheck import ConfigError, Table, load_toml
from sinsbench.protocol.abort import ParameterError
from sinsbench.protocol.od import HEARTBEAT, ObjectDictionary, ObjectMap, parse_address

ICD_RATES_HZ = (100, 200, 400, 1000)
"""The sample rates the ICD gives 0x2000 sub 1, Hz: a profile's ``sampling.rates_hz`` is a subset."""

FORMAT = "sinsbench-device/1"


SIGMA_RATIO = 3.0
"""A trusted correction at its limit is at least this many σ from zero: the floor of the σ limits."""


def review_floors(ranges: Ranges, corrections: int) -> dict[str, tuple[float, str]]:
    """The hard floors of ``[review]`` (SI, and why) for a block of these write-check ranges
    (the EDS's), besides ``f_sigma_max ≤ f_limit / 3`` and ``g_sigma_max ≤ g_limit / 3``
    (:data:`SIGMA_RATIO`). See :func:`load_profile`. ``REVIEW_FLOORS``: the shipped EDS's."""
    f_max, g_max = ranges.f_b_max, ranges.g_b_max
    obj, tilt = f"0x{corrections:04X}", math.degrees(f_max / G0)
    return {
        "f_limit": (f_max, f"the ICD's range of {obj} f_b, {f_max:g} m/s²"),
        "g_limit": (g_max, f"the ICD's range of {obj} g_b, {g_max:g} rad/s"),
        "max_lost_samples": (0, "a lost sample is a gap in the velocity and angle sums the fit integrates"),
        "motion_accel": (
            f_max,
            f"a specific-force shift larger than the largest f_b the block accepts (a {tilt:.2f}° tilt)",
        ),
        "motion_rate": (g_max, "a rate change larger than the largest g_b the block accepts"),
        "motion_scatter": (0.5, "a knock of 0.16 g peak over 0.2 s within a second"),
        "motion_angle": (
            f_max / G0,
            f"a net turn larger than the {tilt:.2f}° tilt whose gravity component is the largest f_b the block accepts",
        ),
        "motion_window_s": (30.0, "a longer window averages a bump's turn or push over more still data"),
    }


def __getattr__(name: str) -> Any:
    """``REVIEW_FLOORS``: :func:`review_floors` of the shipped profile's EDS (read when asked)."""
    if name == "REVIEW_FLOORS":
        od = load_profile().od()
        return review_floors(od.ranges, od.objects.corrections)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


@dataclass(frozen=True)
class DeviceProfile:
    """A device profile.

    Attributes:
        path: the file it came from.
        name: for people (what the wrong-device message calls the block).
        eds: path of the EDS (the object dictionary).
        device_name: what 0x1008 must read (the ICD fixes it).
        vendor_id, product_code: 0x1018 subs 1, 2 when the profile pins them (None: any maker;
            the ICD does not fix them).
        rates_hz: the sample rates the block accepts (the EDS gives no list).
        default_rate_hz: the rate a block powers up with (the EDS's default, checked).
        dv_lsb, dth_lsb: LSBs, m/s and rad (the EDS's defaults, checked).
        uart_baudrate, uart_reply_timeout_s, uart_retries: UART settings.
        can_bitrate, can_node_id, can_sdo_timeout_s, can_heartbeat_factor: CANopen (the bit rate
            checked against the EDS; ``canopen.heartbeat_ms`` is only checked against the EDS's
            0x1017 default, which the block reports and the virtual block starts from).
        objects: the indices of the objects the code uses (``[objects]``).
        preop_only: (index, sub) pairs writable only in pre-operational (sub None = every sub).
        review: the session's go/no-go limits.
        confirm_timeout_s: how long a session's confirmation waits for an answer before writing
            nothing, s (``[session] confirm_timeout_s``, default 120).
        history: the fleet history's check (``[history]``).
        temperature: T_lab and the warm-up wait (``[temperature]``).
        noise: the block's noise specification (``[noise]``; the noise gate, sinsbench/core/allan.py).
        plan_mount_sigma_rad: the bearing's mount to the block every pose plan run with this profile
            states, 1σ per axis, rad (``[plan] mount_sigma_arcsec``; a plan file's own key overrides
            it); None: not stated.
    """

    path: Path
    name: str
    eds: Path
    device_name: str
    vendor_id: int | None
    product_code: int | None
    rates_hz: tuple[int, ...]
    default_rate_hz: int
    dv_lsb: float
    dth_lsb: float
    uart_baudrate: int
    uart_reply_timeout_s: float
    uart_retries: int
    can_bitrate: int
    can_node_id: int
    can_sdo_timeout_s: float
    can_heartbeat_factor: float
    objects: ObjectMap
    preop_only: frozenset[tuple[int, int | None]]
    review: ReviewLimits = ReviewLimits()  # noqa: RUF009 - frozen, shared safely
    confirm_timeout_s: float = 120.0
    history: HistoryLimits = HistoryLimits()  # noqa: RUF009 - frozen, shared safely
    temperature: TemperatureLimits = TemperatureLimits()  # noqa: RUF009 - frozen, shared safely
    noise: NoiseSpec = NoiseSpec()  # noqa: RUF009 - frozen, shared safely
    plan_mount_sigma_rad: float | None = None

    def od(self, uart: bool = False) -> ObjectDictionary:
        """The profile's object dictionary (with the stream-state object for the UART link), its
        objects named by the profile."""
        return load_od(self.eds, self.can_node_id, uart, self.objects)

    @property
    def ranges(self) -> Ranges:
        """The write-check ranges of the coefficient set and the corrections (the EDS's)."""
        return self.od().ranges

    def is_preop_only(self, index: int, sub: int) -> bool:
        return (index, sub) in self.preop_only or (index, None) in self.preop_only


def load_profile(name_or_path: str | Path = "sins-r1") -> DeviceProfile:
    """A device profile by shipped name (``sins-r1``) or by path.

    ``[objects]`` names every object the code uses; each must be in the EDS with the subs the code
    uses (the accelerometer object subs 1–21, the gyro 1–30, both and the corrections' 1–6 with
    ``LowLimit``/``HighLimit``), and the keys the EDS also carries must agree with it (see the
    module doc); otherwise :class:`~sinsbench.files.tomlcheck.ConfigError` naming the file, the
    key and the EDS.

    ``[review]`` (the go/no-go) may be tightened by a profile, never loosened past a hard floor
    from the ICD and the physics; a missing section or key takes the shipped SINS-R1 value
    (:class:`ReviewLimits`), and a value past its floor is refused naming the file, the key and the
    floor (:class:`~sinsbench.files.tomlcheck.ConfigError`, the CLI's exit 3):

    - ``f_limit_mg`` ≤ 5.0986 mg (0.05 m/s²) and ``g_limit_deg_h`` ≤ 20.6265 °/h (1e-4 rad/s): the
      write-check ranges of the corrections in the EDS (shipped 1.0 mg and 10 °/h);
    - ``f_sigma_max_ug`` ≤ ``f_limit`` / 3 and ``g_sigma_max_deg_h`` ≤ ``g_limit`` / 3 (333 µg and
      3.33 °/h with the shipped limits; shipped 30 µg and 1 °/h);
    - ``max_lost_samples`` = 0: a lost sample is a gap in the velocity and angle sums the fit integrates;
    - ``motion_accel_mg`` ≤ 5.0986 mg (0.05 m/s², a 0.29° tilt), ``motion_rate_deg_s`` ≤ 0.00573 °/s
      (1e-4 rad/s), ``motion_scatter_m_s2`` ≤ 0.5 m/s², ``motion_angle_deg`` ≤ 0.29° (the tilt of
      0.05 m/s²), ``motion_window_s`` 2–30 s (shipped 2.0 mg, 0.005 °/s, 0.5 m/s², 0.025°, 10 s).

    The σ limits: a correction trusted at its own limit must be at least :data:`SIGMA_RATIO` = 3 σ
    out of its own noise (a σ limit looser than that trusts what the session cannot tell from
    noise at the very size the review accepts). The motion limits: a
    mean specific force or rate that moved by more than the largest correction the block accepts
    is not the block standing still, and a scatter floor of 0.5 m/s² within 1 s sees a knock of
    0.16 g peak over 0.2 s (the test bump, 0.3 g, scatters 0.95 m/s²). ``max_restarts`` (0–100)
    and ``on_motion`` (``restart``/``abort``) are both safe either way. Limits set in code
    (``dataclasses.replace``, as ``accept`` does for a shaker scenario) are not profiles and are
    not checked here.

    ``[plan] mount_sigma_arcsec`` (optional): the bearing's mount to the block every pose plan run
    with the profile states, checked as a plan file's key (:func:`~sinsbench.files.plan_file.read_mount`);
    a plan file's own key overrides it.
    """
    p = Path(name_or_path)
    if not p.exists():
        p = profiles_dir() / (p.name if p.suffix == ".toml" else f"{p.name}.toml")
    if not p.exists():
        raise ConfigError(f"no device profile {str(name_or_path)!r} (shipped: sins-r1)")
    t = Table(load_toml(p), str(p))
    fmt = t.string("format")
    if fmt != FORMAT:
        raise ConfigError(f"{p}: key 'format' must be {FORMAT!r}, got {fmt!r}")
    name = t.string("name")
    eds = p.parent / t.string("eds")
    if not eds.exists():
        raise ConfigError(f"{p}: key 'eds': no file {eds}")
    device_name = t.string("device_name")
    vendor = t.integer("vendor_id", lo=0, hi=0xFFFFFFFF) if t.has("vendor_id") else None  # optional: a pin
    product = t.integer("product_code", lo=0, hi=0xFFFFFFFF) if t.has("product_code") else None
    s = t.table("sampling")
    assert s is not None
    rates = s.data.get("rates_hz")
    s.used.add("rates_hz")
    if (
        not isinstance(rates, list)
        or not rates
        or not all(isinstance(r, int) and not isinstance(r, bool) and r > 0 for r in rates)
    ):
        raise ConfigError(f"{p}: key 'sampling.rates_hz' must be a list of positive integers (Hz), got {rates!r}")
    odd = [r for r in rates if r not in ICD_RATES_HZ]
    if odd or len(set(rates)) != len(rates):
        raise ConfigError(
            f"{p}: key 'sampling.rates_hz' = {rates!r}: "
            + (f"{odd} not among" if odd else "a rate given twice; each of")
            + f" the ICD's rates {list(ICD_RATES_HZ)} Hz (0x2000 sub 1)"
        )
    default_rate = s.integer("default_rate_hz", lo=1)
    if default_rate not in rates:
        raise ConfigError(f"{p}: key 'sampling.default_rate_hz' = {default_rate} is not in sampling.rates_hz")
    dv_lsb = s.number("dv_lsb_m_s", lo=1e-12, hi=1.0, unit="m/s")
    dth_lsb = s.number("dth_lsb_rad", lo=1e-15, hi=1.0, unit="rad")
    s.finish()
    u = t.table("uart")
    assert u is not None
    baud = u.integer("baudrate", lo=1200, hi=20_000_000)
    reply = u.number("reply_timeout_ms", lo=1.0, hi=10_000.0, unit="ms") / 1e3
    uretries = u.integer("retries", lo=0, hi=20)
    u.finish()
    c = t.table("canopen")
    assert c is not None
    bitrate = c.integer("bitrate", lo=10_000, hi=1_000_000)
    node_id = c.integer("node_id", lo=1, hi=127)
    sdo_t = c.number("sdo_timeout_ms", lo=1.0, hi=60_000.0, unit="ms") / 1e3
    hb_ms = c.number("heartbeat_ms", lo=1.0, hi=65_535.0, unit="ms")
    hbf = c.number("heartbeat_factor", lo=1.0, hi=100.0)
    c.finish()
    o = t.table("objects")
    assert o is not None
    objects = ObjectMap(**{k: o.integer(k, lo=0x1000, hi=0xFFFF) for k in ObjectMap.KEYS})
    raw = o.data.get("preop_only", [])
    o.used.add("preop_only")
    preop: set[tuple[int, int | None]] = set()
    if not isinstance(raw, list):
        raise ConfigError(f'{p}: key \'objects.preop_only\' must be a list of addresses like "0x2100" or "0x2000:1"')
    for item in raw:
        try:
            index, sub = parse_address(str(item))
        except ValueError as exc:
            raise ConfigError(f"{p}: key 'objects.preop_only': {exc}") from None
        preop.add((index, sub if ":" in str(item) or "sub" in str(item) else None))
    o.finish()
    try:
        od = load_od(eds, node_id, False, objects)
    except ConfigError as exc:
        raise ConfigError(f"{p}: key 'eds': {exc}") from None
    ranges = _check_against_eds(p, od, default_rate, dv_lsb, dth_lsb, hb_ms, bitrate)
    # the defaults of a missing [review] are checked too: they must fit this EDS's ranges
    review = _read_review(
        t.table("review", required=False) or Table({}, str(p), "review."), review_floors(ranges, objects.corrections)
    )
    sess = t.table("session", required=False)
    confirm_timeout = 120.0
    if sess is not None:
        confirm_timeout = sess.number("confirm_timeout_s", 120.0, lo=1.0, hi=3600.0, unit="s")
        sess.finish()
    history = _read_history(t.table("history", required=False))
    temperature = _read_temperature(t.table("temperature", required=False))
    noise = _read_noise(t.table("noise", required=False))
    plan_t = t.table("plan", required=False)
    mount = None
    if plan_t is not None:
        mount = read_mount(plan_t)
        plan_t.finish()
    t.finish()
    return DeviceProfile(
        p,
        name,
        eds,
        device_name,
        vendor,
        product,
        tuple(rates),
        default_rate,
        float(od.default(*objects.dv_lsb)),
        float(od.default(*objects.dth_lsb)),
        baud,
        reply,
        uretries,
        bitrate,
        node_id,
        sdo_t,
        hbf,
        objects,
        frozenset(preop),
        review,
        confirm_timeout,
        history,
        temperature,
        noise=noise,
        plan_mount_sigma_rad=mount,
    )


def _read_temperature(t: Table | None) -> TemperatureLimits:
    """``[temperature]``: ``lab_c`` (°C), ``max_rate_c_per_min``, ``window_s``, ``warm_up_timeout_s``
    (a missing section or key: the :class:`TemperatureLimits` default)."""
    d = TemperatureLimits()
    if t is None:
        return d
    out = TemperatureLimits(
        lab_c=t.number("lab_c", d.lab_c, lo=-40.0, hi=85.0, unit="°C"),
        max_rate=t.number("max_rate_c_per_min", d.max_rate * 60.0, lo=1e-4, hi=10.0, unit="°C/min") / 60.0,
        window_s=t.number("window_s", d.window_s, lo=5.0, hi=600.0, unit="s"),
        timeout_s=t.number("warm_up_timeout_s", d.timeout_s, lo=1.0, hi=36000.0, unit="s"),
    )
    t.finish()
    return out


def _read_history(t: Table | None) -> HistoryLimits:
    """``[history]``: the keys of :class:`HistoryLimits` (a missing section or key: its default)."""
    d = HistoryLimits()
    if t is None:
        return d

    def scaled(key: str, default_si: float, scale: float, unit: str, lo: float) -> float:
        return t.number(key, lo=lo, hi=1e5, unit=unit) * scale if t.has(key) else default_si  # a default stays exact

    on_jump = t.string("on_jump", d.on_jump)
    if on_jump not in ("warn", "no-go"):
        raise ConfigError(f'{t.source}: key \'{t.path}on_jump\' must be "warn" or "no-go", got {on_jump!r}')
    h = HistoryLimits(
        jump_sigma=t.number("jump_sigma", d.jump_sigma, lo=1.0, hi=1000.0, unit="σ"),
        on_jump=on_jump,
        min_sessions=t.integer("min_sessions", d.min_sessions, lo=1, hi=100000),
        due_days=t.number("due_days", d.due_days, lo=0.0, hi=36525.0, unit="days"),
        accel_turn_on=scaled("accel_turn_on_ug", d.accel_turn_on, UG, "µg", 0.0),
        gyro_turn_on=scaled("gyro_turn_on_deg_h", d.gyro_turn_on, DEG_PER_H, "°/h", 0.0),
        wander_alpha=t.number("wander_alpha", d.wander_alpha, lo=1e-9, hi=0.5),
        at_spec=t.number("at_spec", d.at_spec, lo=0.01, hi=0.999),
    )
    t.finish()
    return h


def _read_noise(t: Table | None) -> NoiseSpec:
    """``[noise]``: the block's noise specification (a missing section or key: the shipped
    SINS-R1's, :class:`~sinsbench.core.allan.NoiseSpec`). The specs are the block's own (a profile
    of a quieter or noisier make sets its own), each positive and at most a sanity bound far
    beyond any navigation-grade block (1 °/√h, 1000 µg/√Hz); the confidence 0.5–0.9999. The
    specified wander the batch fit carries: :func:`_read_wander`."""
    d = NoiseSpec()
    if t is None:
        return d

    def spec(key: str, default_si: float, scale: float, unit: str, hi: float) -> float:
        return t.number(key, lo=1e-9, hi=hi, unit=unit) * scale if t.has(key) else default_si

    n = NoiseSpec(
        gyro_arw_max=spec("gyro_arw_max_deg_per_sqrt_h", d.gyro_arw_max, DEG_PER_SQRT_H, "°/√h", 1.0),
        accel_vrw_max=spec("accel_vrw_max_ug_per_sqrt_hz", d.accel_vrw_max, UG_PER_SQRT_HZ, "µg/√Hz", 1000.0),
        confidence=t.number("confidence", d.confidence, lo=0.5, hi=0.9999),
        consistency_alpha=t.number("consistency_alpha", d.consistency_alpha, lo=1e-9, hi=0.5),
        wander=_read_wander(t),
    )
    t.finish()
    return n


NO_WANDER = "none"
"""``[noise] bias_wander``'s one value: the block is stated to have no bias wander."""

_FIGURE_KEYS = (
    ("accel_bias_instability_ug", "µg"),
    ("gyro_bias_instability_deg_h", "°/h"),
    ("accel_rrw_ug_per_sqrt_h", "µg/√h"),
    ("gyro_rrw_deg_h_per_sqrt_h", "°/h/√h"),
)


def _read_wander(t: Table) -> WanderSpec:
    """The wander keys of ``[noise]`` (each optional; absent: none specified), in the units of the
    scenario files' ``[noise]`` and of a datasheet: ``accel_bias_instability_ug`` and
    ``gyro_bias_instability_deg_h`` (the stationary 1σ of a Gauss–Markov bias, 0–10⁴ µg and
    0–100 °/h) with their correlation times ``accel_bias_tau_s`` / ``gyro_bias_tau_s`` (1 s–10⁷ s,
    needed with an instability above 0: a Gauss–Markov bias without one is no model), and the bias
    random walks ``accel_rrw_ug_per_sqrt_h`` (0–10⁵ µg/√h) and ``gyro_rrw_deg_h_per_sqrt_h``
    (0–100 °/h/√h). ``bias_wander = "none"`` states that the block has no bias wander at all
    (:attr:`WanderSpec.wander_stated` with every figure 0; a figure left out or 0 alone says
    nothing is known of it); a figure above 0 beside it contradicts it and is refused naming both keys."""
    d = WanderSpec()
    per_sqrt_h = 1.0 / 60.0  # 1/√h in 1/√s
    stated = False
    if t.has("bias_wander"):
        v = t.data["bias_wander"]  # any TOML value: one not "none" is refused below, shown as written
        t.used.add("bias_wander")
        if v != NO_WANDER:
            raise ConfigError(
                f"{t.source}: key '{t.path}bias_wander' must be \"{NO_WANDER}\" (the block has no bias wander), "
                f"got {v!r}; a wander is stated by its figures ({', '.join(t.path + k for k, _ in _FIGURE_KEYS)})"
            )
        stated = True

    def gm(key: str, tau_key: str, scale: float, unit: str, hi: float, tau_default: float) -> tuple[float, float]:
        s = t.number(key, 0.0, lo=0.0, hi=hi, unit=unit) * scale
        if s > 0.0 and not t.has(tau_key):
            raise ConfigError(
                f"{t.source}: key '{t.path}{tau_key}' is needed with {t.path}{key} (the correlation time, s, "
                "of the Gauss–Markov bias the instability is the 1σ of)"
            )
        return s, t.number(tau_key, tau_default, lo=1.0, hi=1e7, unit="s")

    fs, ftau = gm("accel_bias_instability_ug", "accel_bias_tau_s", UG, "µg", 1e4, d.accel_bias_tau_s)
    gs, gtau = gm("gyro_bias_instability_deg_h", "gyro_bias_tau_s", DEG_PER_H, "°/h", 100.0, d.gyro_bias_tau_s)
    spec = WanderSpec(
        accel_bias_instability=fs,
        gyro_bias_instability=gs,
        accel_bias_tau_s=ftau,
        gyro_bias_tau_s=gtau,
        accel_rrw=t.number("accel_rrw_ug_per_sqrt_h", 0.0, lo=0.0, hi=1e5, unit="µg/√h") * UG * per_sqrt_h,
        gyro_rrw=t.number("gyro_rrw_deg_h_per_sqrt_h", 0.0, lo=0.0, hi=100.0, unit="°/h/√h") * DEG_PER_H * per_sqrt_h,
        wander_stated=stated,
    )
    if stated:
        for key, unit in _FIGURE_KEYS:
            if t.has(key) and t.number(key) > 0.0:
                raise ConfigError(
                    f"{t.source}: key '{t.path}bias_wander' = \"{NO_WANDER}\" contradicts {t.path}{key} = "
                    f"{t.number(key):g} {unit}: state the block's wander either as none or by its figures"
                )
    return spec


def _check_against_eds(
    p: Path,
    od: ObjectDictionary,
    default_rate: int,
    dv_lsb: float,
    dth_lsb: float,
    heartbeat_ms: float,
    bitrate: int,
) -> Ranges:
    """The profile's objects have the subs the code uses in the EDS, and its keys the EDS also
    carries say what the EDS says; the EDS's write-check ranges. ConfigError naming the key."""
    eds, o = od.eds_path, od.objects
    needs = {
        "sampling": (3, "rate, dv LSB, dth LSB"),
        "sample": (o.SAMPLE_FIELDS, "the sample's fields"),
        "accelerometer": (ACCEL_SUBS, "the coefficient model's S±, b, M±"),
        "gyro": (GYRO_SUBS, "the coefficient model's K±, bg, N±, F"),
        "corrections": (o.APPLY_SUB, "f_b, g_b, the stamp and the apply flag"),
        "record": (4, "lab date, revision, CRC, power-on counter"),
    }
    for key, (n, what) in needs.items():
        index = getattr(o, key)
        top = od.highest_sub(index)
        if top < n:
            raise ConfigError(
                f"{p}: key 'objects.{key}' = 0x{index:04X}: the EDS {eds} gives it subs up to {top}, "
                f"the code uses 1–{n} ({what})"
            )
    try:
        ranges = od.ranges
    except ParameterError as exc:
        raise ConfigError(f"{p}: key 'eds': 0x{exc.index:04X} sub {exc.sub}: {exc.message}") from None

    def differs(key: str, shown: str, where: str, eds_value: object) -> ConfigError:
        return ConfigError(f"{p}: key '{key}' = {shown} differs from the EDS {eds}: {where} is {eds_value!r}")

    for key, got, addr, unit in (
        ("sampling.dv_lsb_m_s", dv_lsb, o.dv_lsb, "m/s"),
        ("sampling.dth_lsb_rad", dth_lsb, o.dth_lsb, "rad"),
    ):
        want = od.default(*addr)
        if not (isinstance(want, (int, float)) and math.isclose(got, want, rel_tol=1e-6)):
            raise differs(key, f"{got:g} {unit}", f"0x{addr[0]:04X} sub {addr[1]} DefaultValue", want)
    if od.default(*o.rate) != default_rate:
        raise differs(
            "sampling.default_rate_hz", str(default_rate), f"0x{o.sampling:04X} sub 1 DefaultValue", od.default(*o.rate)
        )
    if od.default(HEARTBEAT) != heartbeat_ms:
        hb = od.default(HEARTBEAT)
        raise differs("canopen.heartbeat_ms", f"{heartbeat_ms:g}", f"0x{HEARTBEAT:04X} DefaultValue", hb)
    if od.bitrates and bitrate not in od.bitrates:
        raise ConfigError(
            f"{p}: key 'canopen.bitrate' = {bitrate}: the EDS {eds} supports "
            f"{', '.join(str(b) for b in sorted(od.bitrates))} bit/s ([DeviceInfo] BaudRate_*)"
        )
    return ranges


def _read_review(t: Table, fl: dict[str, tuple[float, str]]) -> ReviewLimits:
    """``[review]`` with the floors ``fl`` (:func:`review_floors`; see :func:`load_profile`)."""
    d = ReviewLimits()

    def refuse(key: str, shown: str, floor: str, why: str) -> ConfigError:
        return ConfigError(
            f"{t.source}: key '{t.path}{key}' = {shown} is looser than its floor of {floor} ({why}); "
            "a profile may tighten the review, never loosen it"
        )

    def capped(key: str, default_si: float, scale: float, unit: str, floor_si: float, why: str) -> float:
        v = t.number(key, lo=0.0, unit=unit) * scale if t.has(key) else default_si  # a default stays exact
        if v > floor_si * (1 + 1e-12):
            raise refuse(key, f"{v / scale:g} {unit}", f"{floor_si / scale:.6g} {unit}", why)
        return v

    on_motion = t.string("on_motion", d.on_motion)
    if on_motion not in ("restart", "abort"):
        raise ConfigError(f'{t.source}: key \'{t.path}on_motion\' must be "restart" or "abort", got {on_motion!r}')
    f_limit = capped("f_limit_mg", d.f_limit, MG, "mg", *fl["f_limit"])
    g_limit = capped("g_limit_deg_h", d.g_limit, DEG_PER_H, "°/h", *fl["g_limit"])
    ratio = f"a correction at its limit must be at least {SIGMA_RATIO:g} σ from zero"
    f_sig = capped("f_sigma_max_ug", d.f_sigma_max, UG, "µg", f_limit / SIGMA_RATIO, f"f_limit_mg / 3: {ratio}")
    g_sig = capped(
        "g_sigma_max_deg_h", d.g_sigma_max, DEG_PER_H, "°/h", g_limit / SIGMA_RATIO, f"g_limit_deg_h / 3: {ratio}"
    )
    lost = t.integer("max_lost_samples", d.max_lost_samples, lo=0)
    window = capped("motion_window_s", d.motion_window_s, 1.0, "s", *fl["motion_window_s"])
    if window < 2.0:
        raise ConfigError(
            f"{t.source}: key '{t.path}motion_window_s' = {window:g} s is shorter than 2 s: the window must be "
            "long against the sway periods (1-10 s) for a mean to tell sway from motion"
        )
    if lost > fl["max_lost_samples"][0]:
        raise refuse("max_lost_samples", str(lost), "0", fl["max_lost_samples"][1])
    r = ReviewLimits(
        f_limit=f_limit,
        g_limit=g_limit,
        f_sigma_max=f_sig,
        g_sigma_max=g_sig,
        max_lost_samples=lost,
        on_motion=on_motion,
        max_restarts=t.integer("max_restarts", d.max_restarts, lo=0, hi=100),
        motion_accel=capped("motion_accel_mg", d.motion_accel, MG, "mg", *fl["motion_accel"]),
        motion_rate=capped("motion_rate_deg_s", d.motion_rate, DEG, "°/s", *fl["motion_rate"]),
        motion_scatter=capped("motion_scatter_m_s2", d.motion_scatter, 1.0, "m/s²", *fl["motion_scatter"]),
        motion_angle=capped("motion_angle_deg", d.motion_angle, DEG, "°", *fl["motion_angle"]),
        motion_window_s=window,
        gyro_prior=(
            t.number("gyro_prior_deg_h", lo=1e-6, hi=1e3, unit="°/h") * DEG_PER_H
            if t.has("gyro_prior_deg_h")
            else d.gyro_prior
        ),
    )
    t.finish()
    return r
