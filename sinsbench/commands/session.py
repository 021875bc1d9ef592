"""``sinsbench demo`` and ``sinsbench countdown``: the pre-launch session, on the built-in virtual
block or on a real one."""

from __future__ import annotations

import argparse
import json
import math
import signal
import threading
from pathlib import Path
from typing import TYPE_CHECKING, Any

from sinsbench.commands.common import (
    STATUS_EXIT,
    FilePath,
    FolderPath,
    LinkUnavailableError,
    UsageError,
    add_can_bus_options,
    add_link_options,
    add_profile_option,
    add_site_options,
    can_options_given,
    create_can_bus,
    integer,
    make_link,
    number,
    open_block,
    profile_from_args,
    resolve_can_bus,
    site_from_args,
)
from sinsbench.core.countdown import STAGES_MAX
from sinsbench.core.units import DEG_PER_H, MG
from sinsbench.errors import EXIT_BLOCK

if TYPE_CHECKING:
    import numpy as np
    from rich.console import Console

    from sinsbench.core.plan import Plan
    from sinsbench.core.site import Site
    from sinsbench.files.device_profile import DeviceProfile
    from sinsbench.history.hook import SessionHistory
    from sinsbench.link import BlockLink
    from sinsbench.session.result import SessionResult
    from sinsbench.session.runner import Session, SessionConfig
    from sinsbench.session.write_repair import RamSet
    from sinsbench.sim.harness import Transport
    from sinsbench.turntable import Turntable


def _add_session_options(p: argparse.ArgumentParser) -> None:
    from sinsbench.session.records import CAN_CAPTURE_FORMATS

    g = p.add_argument_group("session")
    s = number(-math.inf, math.inf, "seconds")  # finite here; bounds and whole marks: sinsbench.core.countdown
    g.add_argument("--align-seconds", type=s, default=60.0, help="alignment window, s (default 60, at most 3600)")
    g.add_argument(
        "--stages",
        type=integer(1, STAGES_MAX),
        help="countdown stages (default 3, 1..10); with a built-in --plan: stages per pose (default the plan's)",
    )
    g.add_argument(
        "--stage-seconds", type=s, default=60.0, help="stage length, s, a whole number of marks (default 60, ≤ 3600)"
    )
    g.add_argument("--mark-seconds", type=s, default=6.0, help="mark interval, s (default 6, at least 0.01)")
    g.add_argument(
        "--settle-seconds",
        type=s,
        default=5.0,
        help="still data needed before aligning, s (5; the settle itself takes at least two motion windows, 20 s)",
    )
    g.add_argument(
        "--plan",
        metavar="NAME|FILE",
        action=FilePath,
        help="a pose plan: a built-in (flip, six-position, ...) or a plan file (default: one pose, no plan)",
    )
    g.add_argument(
        "--slew-rate",
        type=number(0.01, 100.0, "°/s"),
        default=3.0,
        metavar="DEG_S",
        help="the rate a turntable turns at between a plan's poses, °/s (default 3, a launcher's)",
    )
    g.add_argument(
        "--estimator",
        default="batch",
        choices=("batch", "paper"),
        help="batch: one fit over all still data (default, at the Cramér–Rao bound); paper: the paper's chained stages",
    )
    g.add_argument(
        "--write-unobservable",
        action="store_true",
        help="write what the fit gave for corrections the pose cannot observe (default: 0)",
    )
    g.add_argument("--fold", action="store_true", help="fold the corrections into the lab biases and store them")
    g.add_argument(
        "--no-scale-write",
        dest="write_scale",
        action="store_false",
        help="a plan that observes the S± (six-position): write 0x2300 only, the scale errors folded into f_b at "
        "the launch pose (default: the new S± into 0x2100 subs 1-6 too, verified, not stored)",
    )
    g.add_argument("--yes", action="store_true", help="write without asking for confirmation")
    g.add_argument(
        "--run-to-end",
        action="store_true",
        help="run the countdown to its end even when a NO-GO is already certain (default: end it at once)",
    )
    g.add_argument("--json", action="store_true", help="no live view: JSON lines of events, then the result")
    g.add_argument("--record", action=FolderPath, help="record folder (default: records/<UTC time>-<serial>)")
    g.add_argument(
        "--capture-format",
        metavar="FORMAT",
        help="CAN capture file format, by its suffix: " + ", ".join(CAN_CAPTURE_FORMATS) + " (default log)",
    )
    g.add_argument("--operator", metavar="NAME", help="who runs the session (kept in the record's meta.json)")
    g.add_argument("--notes", metavar="TEXT", help="free text for the record's meta.json (vehicle, pad, weather)")
    g.add_argument(
        "--history",
        metavar="PATH|URL|off",
        help="the fleet history: a SQLite file, postgresql://…, or off (default: the user's data folder; "
        "demo: the virtual blocks' history beside it)",
    )
    g.add_argument(
        "--prior",
        choices=("profile", "history"),
        default="profile",
        help="what the fit starts from: the profile's priors (the data alone, default) or the block's history "
        "(each correction's trend and its scatter; a short countdown, e.g. --align-seconds 12 --stages 1 "
        "--stage-seconds 18; a prior the data disagree with is dropped, and the review says so)",
    )


def add_parsers(sub: argparse._SubParsersAction) -> None:
    demo = sub.add_parser("demo", help="the whole session on the built-in virtual SINS-R1 (scenario quiet)")
    demo.add_argument(
        "--link",
        choices=("canopen", "uart"),
        default="canopen",
        help="canopen: a python-can virtual bus (default); uart: a pseudo-terminal",
    )
    demo.add_argument(
        "--scenario", default="quiet", action=FilePath, help="the block's scenario (default quiet: still, biases "
        "0.02-0.05 mg and 1-2 °/h off its lab set)"
    )
    demo.add_argument("--seed", type=integer(0, 2**63 - 1), help="override the scenario's seed (0 or more)")
    demo.add_argument("--realtime", action="store_true", help="stream in real time (default: as fast as the link goes)")
    add_profile_option(demo)
    demo.add_argument(
        "--turntable",
        choices=("virtual",),
        default="virtual",
        help="what turns the block between a --plan's poses: the virtual block's own turntable (the default)",
    )
    add_can_bus_options(demo)  # given: the block and the host share that bus (vcan0, say); else an in-process one
    _add_session_options(demo)
    demo.set_defaults(run=run_demo)
    cd = sub.add_parser("countdown", help="the pre-launch session against a real block")
    add_link_options(cd)
    add_site_options(cd)
    _add_session_options(cd)
    cd.set_defaults(run=run_countdown)


def _config(args: argparse.Namespace) -> SessionConfig:
    from sinsbench.session.runner import SessionConfig

    plan = getattr(args, "plan", None)
    stages = 3 if args.stages is None else args.stages
    if plan is not None:  # the countdown's checks see the plan's stages over all its poses
        stages = min(check_plan_option(plan, args.stages, args.estimator).total_stages, STAGES_MAX)
    return SessionConfig(
        args.align_seconds,
        stages,
        args.stage_seconds,
        args.mark_seconds,
        args.settle_seconds,
        estimator=args.estimator,
        write_unobservable=args.write_unobservable,
        fold=args.fold,
        yes=args.yes,
        run_to_end=args.run_to_end,
        plan=plan,
        plan_stages=args.stages if plan is not None else None,
        slew_rate_rad_s=math.radians(getattr(args, "slew_rate", 3.0)),
        write_scale=getattr(args, "write_scale", True),
        prior=getattr(args, "prior", "profile"),
    )


def _plan_preview(
    config: SessionConfig, site: Site, C_bt0: np.ndarray, noise: Any, mount_sigma_rad: float | None = None
) -> list[str]:
    """Before the session: what the plan will make observable (the plan fit's own covariance, at the
    block's attitude and noise densities, the profile's ``mount_sigma_rad`` where the plan states
    no mount) and its total time (sinsbench.estimators.dwells)."""
    from sinsbench.estimators.dwells import describe_plan, plan_information
    from sinsbench.session.plan_run import with_profile_mount
    from sinsbench.session.poses import resolve_plan

    assert config.plan is not None
    plan, _ = with_profile_mount(resolve_plan(config.plan, C_bt0, config.plan_stages), mount_sigma_rad)
    info = plan_information(plan, site, C_bt0, noise, config.stage_seconds, config.align_seconds)
    return describe_plan(plan, info, config.stage_seconds, config.align_seconds)


def check_plan_option(plan: str, stages: int | None, estimator: str) -> Plan:
    """``--plan`` checked before a link opens: a built-in's name, a shipped plan's or a readable
    plan file (else exit 3 naming the file and key), ``--stages`` only with a built-in one, and a multi-pose plan only
    with an estimator that fits every pose (exit 2)."""
    import numpy as np

    from sinsbench.core.plan import BUILTIN_PLANS
    from sinsbench.session.poses import resolve_plan

    if plan not in BUILTIN_PLANS and stages is not None:
        raise UsageError(f"--stages {stages}: the plan {plan} gives each pose's stages itself")
    resolved = resolve_plan(plan, np.eye(3), stages)
    if resolved.poses > 1 and estimator == "paper":
        raise UsageError(
            f"--plan {plan} has {resolved.poses} poses: the paper estimator is single-pose only (use --estimator batch)"
        )
    return resolved


def _check_record(args: argparse.Namespace) -> None:
    """A ``--record`` that is a file or already holds a session, or a ``--history`` that is neither a
    path nor a postgresql:// URL, is refused before a link opens (and a ``--capture-format`` that is
    none, or one for a UART link)."""
    from sinsbench.session.records import check_capture_format

    if args.capture_format:
        if args.link == "uart":
            raise UsageError(f"--capture-format {args.capture_format}: a UART capture is the raw bytes (capture.bin)")
        check_capture_format(args.capture_format)
    if args.record:
        p = Path(args.record)
        if p.exists() and not p.is_dir():
            raise FileExistsError(f"--record {p} is a file, not a folder")
        if (p / "result.json").exists():
            raise FileExistsError(f"{p} already holds a session record: choose another --record folder")
    if getattr(args, "history", None) is not None and args.history.lower() not in ("off", "none", "no"):
        from sinsbench.history.store import resolve_target

        resolve_target(args.history)  # neither a path nor postgresql://: exit 2 naming --history, no link opened


NO_HISTORY_PRIOR = (
    "--prior history: the block's history has no prior for it (fewer than [history] min_sessions trusted "
    "sessions, or no history): the countdown is its own data alone"
)


def _with_history_prior(
    profile: DeviceProfile, config: SessionConfig, site: Site, history: SessionHistory | None, serial: str | None
) -> tuple[DeviceProfile, SessionConfig]:
    """The profile and config a session runs with, given its block's history: the specified wander
    widened to what the history measured (a block wandering beyond its spec), and the gyro prior:
    the history's per-axis one when gyrocompassing (the east gyro is known to nothing else), else
    the profile's ``[review] gyro_prior_deg_h``. A surveyed session keeps the profile's prior: its
    gyros are measured by the data alone, so the history's jump check stays independent of it,
    unless it asks for the history's prior (``prior="history"``): then the history's gyro and
    accelerometer priors, tested against the data at the end."""
    from dataclasses import replace

    prior = history.prior(serial) if history is not None else None
    gyro: Any = profile.review.gyro_prior
    if prior is not None:
        if prior.wander != profile.noise.wander:
            profile = replace(profile, noise=replace(profile.noise, wander=prior.wander))
        if (site.azimuth_rad is None or config.prior == "history") and prior.gyro is not None:
            gyro = prior.gyro
        if config.prior == "history":
            config = replace(config, accel_prior=prior.accel)
    return profile, replace(config, gyro_prior=gyro)


def _run(
    args: argparse.Namespace,
    out: Console,
    link: BlockLink,
    info: dict[str, Any],
    profile: DeviceProfile,
    site: Site,
    extra: dict[str, Any] | None = None,
    config: SessionConfig | None = None,
    turntable: Turntable | None = None,
    virtual: dict[str, Any] | None = None,
    journal: Path | None = None,
    ram: RamSet | None = None,
) -> tuple[SessionResult, Session]:
    from dataclasses import asdict

    from sinsbench import __version__
    from sinsbench.console import ConsoleUI, redraws, site_text
    from sinsbench.core.alignment import GyroPrior
    from sinsbench.protocol.od import SERIAL_NUMBER
    from sinsbench.session.records import RecordWriter, default_record_dir, jsonable, session_meta
    from sinsbench.session.runner import Session

    config = config or _config(args)
    serial = "block"
    try:
        serial = str(link.read(*SERIAL_NUMBER))
    except Exception:
        pass
    folder = Path(args.record) if args.record else default_record_dir(serial)
    history, where = None, getattr(args, "history", None)
    if where is None or where.lower() not in ("off", "none", "no"):
        from sinsbench.history.hook import SessionHistory

        def history_event(ev: dict[str, Any]) -> None:
            record.event(ev)
            if args.json:
                emit(ev)

        history = SessionHistory(
            where, profile, None if args.json else out, history_event, folder, virtual=virtual is not None
        )
    # what the block's history knows, handed to the session as values: its measured wander and,
    # gyrocompassing, its gyros (else the profile's gyro prior)
    profile, config = _with_history_prior(profile, config, site, history, None if serial == "block" else serial)
    meta_extra: dict[str, Any] = {"operator": args.operator, "notes": args.notes}
    if virtual is not None:  # a virtual block (its scenario, seed): marked, and kept out of the fleet history
        meta_extra["virtual_block"] = virtual
    record = RecordWriter(folder, meta_extra)
    # what is known before the block is asked anything: a session that ends in identify (a link
    # error, a wrong device) still leaves its meta.json; identify writes the whole one
    record.meta(session_meta(__version__, info, profile.path, site, asdict(config), None, []))

    def emit(ev: dict[str, Any]) -> None:
        print(json.dumps(ev, default=jsonable), flush=True)

    if config.prior == "history" and config.accel_prior is None and not isinstance(config.gyro_prior, GyroPrior):
        ev = {"event": "warning", "message": NO_HISTORY_PRIOR}  # asked for, none to be had: said, in the record too
        record.event(ev)
        if args.json:
            emit(ev)
        else:
            out.print(NO_HISTORY_PRIOR)

    session = Session(
        link, profile, site, config, record, on_event=emit if args.json else None, link_info=info,
        history_check=history.check if history is not None else None, turntable=turntable, journal_dir=journal,
        opened_ram=ram,
    )
    if history is not None and serial != "block":  # the live view shows this block's trend beside the estimate
        session.view.history_predicted = history.predicted(serial)
    signals = SessionSignals(session)
    with signals:  # until the record is closed: a second signal does not cut it short
        try:  # the capture starts here: whatever fails from now on closes the record with every frame
            link.start_capture(record.open_capture(info["kind"], args.capture_format))
            if args.json:
                result = session.run()  # no prompt: without --yes nothing is written, and it says so
            else:
                result = ConsoleUI(out, site_text(site), live=redraws(out)).run(session)
            for name in signals.names[1:]:
                record.event({"event": "signal", "signal": name, "message": "ignored: the session was already ending"})
        finally:
            record.close()
    if history is not None:  # from the closed record, as `sinsbench history import` does
        result.extra = {**result.extra, "history": history.store(folder)}
    if signals.received:
        result.signal = signals.names[0]
    if extra:
        result.extra = {**result.extra, **extra}
    return result, session


class SessionSignals:
    """SIGINT, SIGTERM and SIGHUP during a session: the first ends it like a Ctrl-C (a
    KeyboardInterrupt where the session is, so a write in progress is put back and the record
    gets its outcome and result.json); any later one, or one after the outcome, is only noted
    (nothing is left half-done). The process then exits with 128 + the first signal's number
    (130, 143, 129). Handlers are installed only in the main thread and put back on exit."""

    SIGNALS = ("SIGINT", "SIGTERM", "SIGHUP")

    def __init__(self, session: Session) -> None:
        self.session = session
        self.received: list[int] = []
        self._old: dict[int, Any] = {}

    @property
    def names(self) -> list[str]:
        return [signal.Signals(s).name for s in self.received]

    @property
    def exit_code(self) -> int | None:
        return 128 + self.received[0] if self.received else None

    def _handler(self, signum: int, frame: Any) -> None:
        self.received.append(signum)
        self.session.abort()
        if len(self.received) == 1:
            self.session.ctx.signal = signal.Signals(signum).name  # result.json says what ended it
        if len(self.received) == 1 and self.session.view.status is None:
            name = signal.Signals(signum).name
            raise KeyboardInterrupt("" if signum == signal.SIGINT else f"ended by {name}")

    def __enter__(self) -> SessionSignals:
        if threading.current_thread() is threading.main_thread():
            for name in self.SIGNALS:
                sig = getattr(signal, name, None)
                if sig is not None:
                    self._old[sig] = signal.signal(sig, self._handler)
        return self

    def __exit__(self, *exc: object) -> None:
        for sig, old in self._old.items():
            signal.signal(sig, old)
        self._old.clear()


def _finish(args: argparse.Namespace, out: Console, result: SessionResult) -> int:
    from sinsbench.console import summary_line
    from sinsbench.session.records import jsonable

    if args.json:
        print(json.dumps(result.to_dict(), default=jsonable), flush=True)
    else:
        out.print(summary_line(result), soft_wrap=True)
        if result.record:
            out.print(f"record: {result.record}")
    if result.signal:
        return 128 + int(signal.Signals[result.signal])  # 130 SIGINT, 143 SIGTERM, 129 SIGHUP
    if result.wrong_device:
        return EXIT_BLOCK
    return STATUS_EXIT[result.status]


def run_countdown(args: argparse.Namespace, out: Console) -> int:
    profile = profile_from_args(args)
    site = site_from_args(args)
    config = _config(args)  # every option and file checked (an impossible session refused) before the link opens
    _check_record(args)
    opened = open_block(args, profile, budget=True)  # a bus that cannot carry the stream: refused, exit 2
    try:
        result, _ = _run(args, out, opened.link, opened.info, profile, site, config=config, ram=opened.ram)
    finally:
        opened.link.close()
    return _finish(args, out, result)


def run_demo(args: argparse.Namespace, out: Console) -> int:
    from functools import partial

    import numpy as np

    from sinsbench.sim.harness import connect, new_block
    from sinsbench.sim.scenarios import load_scenario
    from sinsbench.sim.uart_server import IN_PROCESS_REPLY_TIMEOUT_S

    sc = load_scenario(args.scenario)
    config = _config(args)  # checked before the virtual block and its link are started
    _check_record(args)
    from sinsbench.files.write_journal import journal_dir

    journal = journal_dir(virtual=True)  # a demo's block has a real one's identity: never a real block's journal
    seed = sc.seed if args.seed is None else args.seed
    profile = profile_from_args(args)  # the block's and the host's (default: the shipped SINS-R1)
    speed = 1.0 if args.realtime else None
    transport: Transport = "can" if args.link == "canopen" else "uart-pty"
    block = new_block(sc.spec, seed, transport, profile)
    if args.link == "uart" and can_options_given(args):
        raise UsageError(f"{', '.join(can_options_given(args))}: CAN bus options; this is --link uart")
    on_bus: dict[str, Any] = {}  # the block on the bus python-can's options name (else a virtual bus of its own)
    make_kw: dict[str, Any] = {}
    bus_text = "a python-can virtual bus"
    if args.link == "canopen" and can_options_given(args):
        import can

        bus = resolve_can_bus(args, profile.can_bitrate)
        try:
            on_bus = {"bus": create_can_bus(args, bus), "interface": bus.interface, "channel": bus.channel}
        except (can.CanError, OSError, ValueError, ImportError) as exc:
            raise LinkUnavailableError(f"cannot open CAN bus {bus.describe()}: {exc}") from None
        make_kw["bus_factory"] = lambda: create_can_bus(args, bus)
        bus_text = f"CAN bus {bus.describe()}"
    # the in-process block shares the CPU with the host: a generous timeout (not the profile's real-block one)
    make = partial(make_link, profile=profile, reply_timeout_s=IN_PROCESS_REPLY_TIMEOUT_S, **make_kw)
    with connect(block, transport, make, speed, **on_bus) as h:
        if not args.json:
            where = bus_text if args.link == "canopen" else f"pseudo-terminal {h.address.port}"
            out.print(
                f"[bold]demo[/]: virtual SINS-R1 ({sc.name}: {sc.description}) on {where}, "
                f"{'real time' if args.realtime else 'as fast as the link carries'}",
                soft_wrap=True,
            )
        truth = block.truth()
        table = None
        if config.plan is not None:
            from sinsbench.sim.turntable import UNPACED_LEAD_S, VirtualTurntable

            # --turntable virtual: the block's own; unpaced, each move where the session's samples put it
            table = VirtualTurntable(block, start_lead_s=0.0 if args.realtime else UNPACED_LEAD_S)
            if not args.json:
                mount = profile.plan_mount_sigma_rad
                for line in _plan_preview(config, sc.spec.site, block.attitude(), sc.spec.noise, mount):
                    out.print(line, soft_wrap=True, markup=False)
        result, _session = _run(
            args,
            out,
            h.link,
            h.address.info(),
            profile,
            sc.spec.site,
            {"demo_truth": {"f_b_m_s2": truth.f_b, "g_b_rad_s": truth.g_b}},
            config,
            table,
            virtual={"scenario": sc.name, "seed": seed},
            journal=journal,
        )
        # the truth to compare, referred to the end of the countdown (bias wander and warm-up included)
        # and in the launch pose (a plan's last dwell)
        truth = block.truth_now()
        result.extra["demo_truth"] = {
            "f_b_m_s2": truth.f_b,
            "g_b_rad_s": truth.g_b,
            "at": "end of the session",
            "pose": "launch (last dwell)" if table is not None else "the only one",
        }
    if not args.json and result.corrections is not None:
        out.print()
        f = np.asarray(result.corrections.f_b.value)
        g = np.asarray(result.corrections.g_b.value)
        out.print(
            "the simulator's truth for this power-up: f_b = ["
            + ", ".join(f"{x / MG:+.4f}" for x in truth.f_b)
            + "] mg, g_b = ["
            + ", ".join(f"{x / DEG_PER_H:+.4f}" for x in truth.g_b)
            + "] °/h; estimated g_b = ["
            + ", ".join(f"{x / DEG_PER_H:+.4f}" for x in g)
            + f"] °/h, f_b = [{', '.join(f'{x / MG:+.4f}' for x in f)}] mg",
            soft_wrap=True,
        )
    return _finish(args, out, result)
