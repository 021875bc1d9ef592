"""Device profiles (``profiles/*.toml``): what a make of block is, how its links are set, where
its coefficients live. A missing or malformed key is refused with an error naming file and key."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from sinsbench.core.coefficients import F_B_MAX, G_B_MAX
from sinsbench.core.review_limits import HistoryLimits, ReviewLimits
from sinsbench.core.units import DEG, DEG_PER_H, MG, UG
from sinsbench.files.resources import profiles_dir
from sinsbench.files.tomlcheck import ConfigError, Table, load_toml
from sinsbench.protocol.od import ObjectDictionary, load_od, parse_address

FORMAT = "sinsbench-device/1"


SIGMA_RATIO = 3.0
"""A trusted correction at its limit is at least this many σ from zero: the floor of the σ limits."""

REVIEW_FLOORS: dict[str, tuple[float, str]] = {
    "f_limit": (F_B_MAX, "the ICD's range of 0x2300 f_b, 0.05 m/s²"),
    "g_limit": (G_B_MAX, "the ICD's range of 0x2300 g_b, 1e-4 rad/s"),
    "max_lost_samples": (0, "a lost sample is a gap in the velocity and angle sums the fit integrates"),
    "motion_accel": (F_B_MAX, "a specific-force shift larger than the largest f_b the block accepts (a 0.29° tilt)"),
    "motion_rate": (G_B_MAX, "a rate change larger than the largest g_b the block accepts"),
    "motion_scatter": (0.5, "a knock of 0.16 g peak over 0.2 s within a second"),
}
"""The hard floors of ``[review]`` (SI, and why), besides ``f_sigma_max ≤ f_limit / 3`` and
``g_sigma_max ≤ g_limit / 3`` (:data:`SIGMA_RATIO`). See :func:`load_profile`."""


@dataclass(frozen=True)
class DeviceProfile:
    """A device profile.

    Attributes:
        path: the file it came from.
        name, description: for people.
        eds: path of the EDS (the object dictionary).
        device_name: what 0x1008 must read (the ICD fixes it).
        vendor_id, product_code: 0x1018 subs 1, 2 when the profile pins them (None: any maker;
            the ICD does not fix them).
        rates_hz, default_rate_hz: sample rates.
        dv_lsb, dth_lsb: LSBs, m/s and rad.
        uart_baudrate, uart_reply_timeout_s, uart_retries: UART settings.
        can_bitrate, can_node_id, can_sdo_timeout_s, can_heartbeat_s, can_heartbeat_factor: CANopen.
        accel_index, gyro_index, corrections_index, record_index: object indices.
        preop_only: (index, sub) pairs writable only in pre-operational (sub None = every sub).
        review: the session's go/no-go limits.
        confirm_timeout_s: how long a session's confirmation waits for an answer before writing
            nothing, s (``[session] confirm_timeout_s``, default 120).
    """

    path: Path
    name: str
    description: str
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
    can_heartbeat_s: float
    can_heartbeat_factor: float
    accel_index: int
    gyro_index: int
    corrections_index: int
    record_index: int
    preop_only: frozenset[tuple[int, int | None]]
    review: ReviewLimits = ReviewLimits()  # noqa: RUF009 - frozen, shared safely
    confirm_timeout_s: float = 120.0
    history: HistoryLimits = HistoryLimits()  # noqa: RUF009 - frozen, shared safely

    def od(self, uart: bool = False) -> ObjectDictionary:
        """The profile's object dictionary (with 0x2001 for the UART link)."""
        return load_od(self.eds, self.can_node_id, uart)

    def is_preop_only(self, index: int, sub: int) -> bool:
        return (index, sub) in self.preop_only or (index, None) in self.preop_only


def load_profile(name_or_path: str | Path = "sins-r1") -> DeviceProfile:
    """A device profile by shipped name (``sins-r1``) or by path.

    ``[review]`` (the go/no-go) may be tightened by a profile, never loosened past a hard floor
    from the ICD and the physics; a missing section or key takes the shipped SINS-R1 value
    (:class:`ReviewLimits`), and a value past its floor is refused naming the file, the key and the
    floor (:class:`~sinsbench.files.tomlcheck.ConfigError`, the CLI's exit 3):

    - ``f_limit_mg`` ≤ 5.0986 mg (0.05 m/s²) and ``g_limit_deg_h`` ≤ 20.6265 °/h (1e-4 rad/s): the
      ICD's write-check ranges of 0x2300 (shipped 1.0 mg and 10 °/h);
    - ``f_sigma_max_ug`` ≤ ``f_limit`` / 3 and ``g_sigma_max_deg_h`` ≤ ``g_limit`` / 3 (333 µg and
      3.33 °/h with the shipped limits; shipped 30 µg and 1 °/h);
    - ``max_lost_samples`` = 0: a lost sample is a gap in the velocity and angle sums the fit integrates;
    - ``motion_accel_mg`` ≤ 5.0986 mg (0.05 m/s², a 0.29° tilt), ``motion_rate_deg_s`` ≤ 0.00573 °/s
      (1e-4 rad/s), ``motion_scatter_m_s2`` ≤ 0.5 m/s² (shipped 2.0 mg, 0.005 °/s, 0.5 m/s²).

    The σ limits: a correction trusted at its own limit must be at least :data:`SIGMA_RATIO` = 3 σ
    out of its own noise (a σ limit looser than that trusts what the session cannot tell from
    noise at the very size the review accepts). The motion limits: a
    mean specific force or rate that moved by more than the largest correction the block accepts
    is not the block standing still, and a scatter floor of 0.5 m/s² within 1 s sees a knock of
    0.16 g peak over 0.2 s (the test bump, 0.3 g, scatters 0.95 m/s²). ``max_restarts`` (0–100)
    and ``on_motion`` (``restart``/``abort``) are both safe either way. Limits set in code
    (``dataclasses.replace``, as ``accept`` does for a shaker scenario) are not profiles and are
    not checked here.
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
    description = t.string("description", "")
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
    hb = c.number("heartbeat_ms", lo=1.0, hi=65_535.0, unit="ms") / 1e3
    hbf = c.number("heartbeat_factor", lo=1.0, hi=100.0)
    c.finish()
    o = t.table("objects")
    assert o is not None
    idx = {k: o.integer(k, lo=0x1000, hi=0xFFFF) for k in ("accelerometer", "gyro", "corrections", "record")}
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
    review = _read_review(t.table("review", required=False))
    sess = t.table("session", required=False)
    confirm_timeout = 120.0
    if sess is not None:
        confirm_timeout = sess.number("confirm_timeout_s", 120.0, lo=1.0, hi=3600.0, unit="s")
        sess.finish()
    history = _read_history(t.table("history", required=False))
    t.finish()
    return DeviceProfile(
        p,
        name,
        description,
        eds,
        device_name,
        vendor,
        product,
        tuple(rates),
        default_rate,
        dv_lsb,
        dth_lsb,
        baud,
        reply,
        uretries,
        bitrate,
        node_id,
        sdo_t,
        hb,
        hbf,
        idx["accelerometer"],
        idx["gyro"],
        idx["corrections"],
        idx["record"],
        frozenset(preop),
        review,
        confirm_timeout,
        history,
    )


def _read_history(t: Table | None) -> HistoryLimits:
    """``[history]``: the keys of :class:`HistoryLimits` (a missing section or key: its default)."""
    d = HistoryLimits()
    if t is None:
        return d
    on_jump = t.string("on_jump", d.on_jump)
    if on_jump not in ("warn", "no-go"):
        raise ConfigError(f'{t.source}: key \'{t.path}on_jump\' must be "warn" or "no-go", got {on_jump!r}')
    h = HistoryLimits(
        jump_sigma=t.number("jump_sigma", d.jump_sigma, lo=1.0, hi=1000.0, unit="σ"),
        on_jump=on_jump,
        min_sessions=t.integer("min_sessions", d.min_sessions, lo=1, hi=100000),
        due_days=t.number("due_days", d.due_days, lo=0.0, hi=36525.0, unit="days"),
    )
    t.finish()
    return h


def _read_review(t: Table | None) -> ReviewLimits:
    """``[review]`` with the floors of :data:`REVIEW_FLOORS` (see :func:`load_profile`)."""
    d = ReviewLimits()
    if t is None:
        return d

    def refuse(key: str, shown: str, floor: str, why: str) -> ConfigError:
        return ConfigError(
            f"{t.source}: key '{t.path}{key}' = {shown} is looser than its floor of {floor} ({why}); "
            "a profile may tighten the review, never loosen it"
        )

    def capped(key: str, default_si: float, scale: float, unit: str, floor_si: float, why: str) -> float:
        v = t.number(key, default_si / scale, lo=0.0, unit=unit) * scale
        if v > floor_si * (1 + 1e-12):
            raise refuse(key, f"{v / scale:g} {unit}", f"{floor_si / scale:.6g} {unit}", why)
        return v

    fl = REVIEW_FLOORS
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
    )
    t.finish()
    return r
