"""Shared fixtures and strategies."""

from __future__ import annotations

import sys

# The suite's own bytecode (sinsbench, drivers, and pytest's assertion-rewritten test modules) is
# cached in __pycache__ even where PYTHONDONTWRITEBYTECODE is set (it is on the project's shared
# machine): without the cache each xdist worker spent ~6 s of CPU rewriting and compiling the
# tests at every run, and each `python -m sinsbench.cli` a test starts ~0.25 s compiling sinsbench
# (those processes read the cache this one writes). __pycache__ is in .gitignore.
sys.dont_write_bytecode = False

# One BLAS thread in every xdist worker, as the CLI has (sinsbench.cli.single_threaded_blas): set
# before numpy loads. The matrices are small; OpenBLAS's pool of two threads per worker only spins,
# and on two cores two workers' pools took CPU from each other and from the blocks they test.
from sinsbench.cli import single_threaded_blas  # noqa: E402

single_threaded_blas()

import numpy as np  # noqa: E402
import pytest  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from sinsbench.core.coefficients import CoefficientSet, SensorTriad  # noqa: E402
from sinsbench.files.coefficient_file import load_coefficients  # noqa: E402


def _arr(n: int, lo: float, hi: float) -> st.SearchStrategy[np.ndarray]:
    return st.lists(st.floats(lo, hi, allow_nan=False), min_size=n, max_size=n).map(np.array)


def _triad(bias_max: float) -> st.SearchStrategy[SensorTriad]:
    return st.builds(
        SensorTriad,
        _arr(3, 0.9, 1.1),
        _arr(3, 0.9, 1.1),
        _arr(3, -bias_max, bias_max),
        _arr(6, -0.05, 0.05),
        _arr(6, -0.05, 0.05),
    )


coefficient_sets = st.builds(CoefficientSet, _triad(0.5), _triad(1e-3), _arr(9, -1e-4, 1e-4))
"""Any coefficient set the ICD's write checks accept."""


@pytest.fixture(autouse=True)
def _own_history(tmp_path_factory: pytest.TempPathFactory, monkeypatch: pytest.MonkeyPatch) -> None:
    """Every test's sessions go to a fleet history of its own (XDG_DATA_HOME), never the user's:
    a demo's block has one serial, and its earlier sessions in another test must not judge it."""
    monkeypatch.setenv("XDG_DATA_HOME", str(tmp_path_factory.mktemp("xdg-data")))
    # and a write journal of its own (sinsbench/files/write_journal.py), inherited by its processes
    monkeypatch.setenv("SINSBENCH_JOURNAL_DIR", str(tmp_path_factory.mktemp("journal")))


@pytest.fixture(scope="session")
def lab() -> CoefficientSet:
    """The shipped example lab set."""
    return load_coefficients("sins-r1-lab")


# --- links to the virtual block ------------------------------------------------------------
import contextlib  # noqa: E402
import functools  # noqa: E402
import os  # noqa: E402
import threading  # noqa: E402
import time  # noqa: E402
from collections.abc import Iterator  # noqa: E402

from sinsbench.sim.block import VirtualBlock  # noqa: E402
from sinsbench.sim.scenarios import load_scenario  # noqa: E402

HAVE_VCAN0 = os.path.exists("/sys/class/net/vcan0")
TEST_REPLY_TIMEOUT_S = 2.0
"""Reply timeout of a test link (UART reply, CANopen SDO), s. The ICD's 50 ms is a real block's
firmware answering; the virtual block's replies share two loaded CPU cores with the host and every
other test, so a test link waits generously. Tests of the timeout itself set a short one
(:func:`set_reply_timeout`) only where no reply is due."""
VCAN0 = pytest.param(
    "can-vcan0",
    marks=[
        pytest.mark.skipif(not HAVE_VCAN0, reason="no SocketCAN vcan0 on this machine (no CAN in the kernel)"),
        pytest.mark.xdist_group("vcan0"),  # one real bus: its tests on one worker (--dist loadgroup)
    ],
)
"""The link kind on SocketCAN's vcan0, where the kernel has it."""
LINKS = ["uart-pty", "uart-tcp", "can-virtual", VCAN0]
_TRANSPORTS = {"uart-pty": ("uart-pty", {}), "uart-tcp": ("uart-tcp", {}), "can-virtual": ("can", {})}
_TRANSPORTS["can-vcan0"] = ("can", {"interface": "socketcan", "channel": "vcan0"})


@contextlib.contextmanager
def open_link(
    kind: str,
    scenario: str = "quiet",
    seed: int = 1,
    speed: float | None = None,
    start: bool = True,
    spec=None,
    setup=None,
    profile=None,
    **link_kw,
) -> Iterator[tuple[VirtualBlock, object, object]]:
    """A virtual block served on ``kind`` and a driver connected to it: (block, server, link), through
    the one harness (:mod:`sinsbench.sim.harness`) and the CLI's own driver factory
    (:func:`sinsbench.commands.common.make_link`). ``profile`` describes the block and the link
    (default: the shipped one); ``link_kw`` are the driver's own arguments."""
    from sinsbench.commands.common import make_link
    from sinsbench.files.device_profile import load_profile
    from sinsbench.sim.harness import connect, new_block

    transport, where = _TRANSPORTS[kind]
    profile = profile or load_profile()
    spec = spec or load_scenario(scenario).spec
    link_kw.setdefault("reply_timeout" if kind.startswith("uart") else "sdo_timeout", TEST_REPLY_TIMEOUT_S)
    block = new_block(spec, seed, transport, profile)
    if setup is not None:
        setup(block)  # before the block streams a single sample
    make = functools.partial(make_link, profile=profile, **link_kw)
    if kind == SLCAN_HERE:
        with _behind_slcan(block, make, speed, start) as opened:
            yield opened
        return
    with connect(block, transport, make, speed, start_stream=start, **where) as h:
        yield block, h.server, h.link


SLCAN = "can-slcan"
"""The CAN link kind across processes: the virtual block in a second process (``sinsbench sim
--link canopen --slcan``) behind an emulated slcan adapter on a pseudo-terminal, the host on
python-can's own ``slcan`` interface (:func:`open_slcan_link`). The block is not in this process,
so only tests that need no fault hook run on it."""


@contextlib.contextmanager
def open_slcan_link(scenario: str = "quiet", seed: int = 1, speed: str = "1", profile=None, **link_kw):
    """A CANopen link through python-can's ``slcan`` driver to a virtual block served by ``sinsbench
    sim --link canopen --slcan`` in another process (the options it prints: ``-i slcan -c
    /dev/pts/N -b 1000000``); the process is ended when the block of the ``with`` ends."""
    import subprocess
    import sys

    from sinsbench.commands.common import make_link
    from sinsbench.files.device_profile import load_profile
    from sinsbench.link import LinkAddress

    cmd = [sys.executable, "-m", "sinsbench.cli", "sim", "--link", "canopen", "--slcan"]
    cmd += ["--scenario", scenario, "--seed", str(seed), "--speed", speed]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert proc.stdout is not None
    try:
        options = ""
        while not options.startswith("-i slcan"):
            options = proc.stdout.readline()
            if not options:
                raise AssertionError(f"sim --slcan printed no options: {proc.communicate()[1]}")
        words = options.split()
        device = words[words.index("-c") + 1]
        bitrate = int(words[words.index("-b") + 1])
        link_kw.setdefault("sdo_timeout", TEST_REPLY_TIMEOUT_S)
        link_kw.setdefault("sleep_after_open", 0)  # python-can's slcan waits 2 s for a USB adapter's reset
        address = LinkAddress("canopen", interface="slcan", channel=device, bitrate=bitrate)
        link = make_link(address, profile or load_profile(), **link_kw)
        link.open()
        try:
            yield link
        finally:
            link.close()
    finally:
        proc.terminate()
        proc.communicate(timeout=30)


SLCAN_HERE = "can-slcan-pty"
"""The CAN link kind through python-can's real ``slcan`` driver in this process: the virtual block
on a virtual bus behind the emulated slcan adapter on a pseudo-terminal (the block's fault hooks
at hand, unlike :data:`SLCAN`'s second process). Not in :data:`LINKS`: a few of the link tests
run on it (tests/test_can_slcan.py), the driver reads its port a byte at a time."""
_TRANSPORTS[SLCAN_HERE] = ("can", {})


@contextlib.contextmanager
def _behind_slcan(block, make, speed, start: bool):
    """Serve ``block`` behind an slcan adapter on a pty; yield (block, server, link) with the link
    on python-can's slcan interface to it (opened, streaming when ``start``)."""
    from sinsbench.link import LinkAddress
    from sinsbench.sim.harness import serve
    from sinsbench.sim.slcan_adapter import SlcanAdapter

    channel = f"slcan-test-{os.getpid()}-{id(block)}"
    pace = 1.0 if speed is None else speed  # real time unless asked: the driver's CPU grows with the frame rate
    with serve(block, "can", pace, interface="virtual", channel=channel) as served, SlcanAdapter(channel) as adapter:
        address = LinkAddress("canopen", interface="slcan", channel=adapter.device, bitrate=adapter.bitrate)
        link = make(address, sleep_after_open=0)
        link.open()
        try:
            if start:
                link.start_stream()
            yield block, served.server, link
        finally:
            link.close()


HANG_S = 120.0
"""How long a helper waits for what it waits for before it calls the test stuck: a guard against a
hang, never a measurement (a loaded two-core machine runs the virtual block several times slower)."""


def recording(link, kind: str, folder):
    """A :class:`~sinsbench.session.records.RecordWriter` in ``folder`` whose capture ``link``
    writes as it goes (the UART bytes or the CAN frames, by ``kind``)."""
    from sinsbench.session.records import RecordWriter

    record = RecordWriter(folder)
    link.start_capture(record.open_uart_capture() if kind.startswith("uart") else record.open_can_capture())
    return record


def collect(link, n: int, timeout: float = HANG_S):
    """At least ``n`` samples from ``link`` (a stuck stream fails the test after ``timeout`` s)."""
    import time

    from sinsbench.protocol.samples import SampleBatch

    out, got, end = [], 0, time.monotonic() + timeout
    while got < n:
        if time.monotonic() > end:
            raise AssertionError(f"only {got} of {n} samples in {timeout} s")
        b = link.read_samples(0.2)
        out.append(b)
        got += len(b)
    return SampleBatch.concat(out)


def set_reply_timeout(link, seconds: float) -> None:
    """Change a link's reply timeout (UART reply or CANopen SDO) after it was opened, s."""
    link.set_reply_window(seconds)


NO_REPLY_DUE_S = 0.05
"""The reply window of a test link's try whose reply the virtual block will not send (the ICD's
50 ms): a window that is meant to expire may be short; every reply that is due keeps
:data:`TEST_REPLY_TIMEOUT_S`."""


def short_window_for_lost_replies(link, block: VirtualBlock) -> None:
    """From now on, each one-try request of ``link`` (a driver's ``_send_read``/``_send_write``)
    whose reply ``block`` is known not to send in time waits only :data:`NO_REPLY_DUE_S` instead of
    the generous window; every other try keeps the link's window. Known from the block's fault
    hooks at the moment the try is sent: the block is silent (a pulled cable), its replies are
    late (``reply_delay_s`` > 0: tests set it above this window), it loses the next reply
    (``drop_replies``), or this write cuts its power (``power_cut_after_writes`` == 1, a store with
    ``cut_during_store``) — then the wrapper waits for the cut (the power-on count moves) and the
    end of the reboot (``dark_until``: events and a clock, not a margin) before the link's next
    try, which therefore meets the rebooted block as it did after a whole 2 s window (a write the
    block refuses is not expected where this is used). Each of these tries cost a whole generous
    window before (2 s)."""
    from sinsbench.protocol.od import STORE

    def no_reply_due(index: int, sub: int, is_write: bool) -> tuple[bool, bool]:
        f = block.faults
        cut = is_write and (f.power_cut_after_writes == 1 or (f.cut_during_store and (index, sub) == STORE))
        return (f.silent or f.reply_delay_s > 0 or f.drop_replies > 0 or cut), cut

    def after_lost(power: int):  # the cut happened (the power-on count moved) and the reboot is over
        wait_until(
            lambda: block.power_on_counter != power and time.monotonic() >= block.dark_until,
            30.0,
            "the block's power cut and reboot",
        )

    def lost(index: int, sub: int, is_write: bool):
        due, cut = no_reply_due(index, sub, is_write)
        return (functools.partial(after_lost, block.power_on_counter) if cut else True) if due else False

    short_window_when(link, lost)


def short_window_when(link, lost) -> None:
    """Wrap ``link``'s one-try requests: a try for which ``lost(index, sub, is_write)`` is true when
    it is sent (no reply will come) waits :data:`NO_REPLY_DUE_S`; the link's own window is back for
    the next. ``lost`` may return a callable instead of True, called after that try (to wait for
    what the lost reply stands for, a reboot, say)."""

    def wrap(send, is_write: bool):
        def one_try(index: int, sub: int, *data):
            then = lost(index, sub, is_write)
            if not then:
                return send(index, sub, *data)
            window = link.reply_window_s
            link.set_reply_window(min(window, NO_REPLY_DUE_S))
            try:
                return send(index, sub, *data)
            finally:
                link.set_reply_window(window)
                if callable(then):
                    then()

        return one_try

    link._send_read = wrap(link._send_read, False)
    link._send_write = wrap(link._send_write, True)


def ask_in_thread(link, result: dict) -> threading.Thread:
    """Read 0x2400 sub 2 from ``link`` in a thread of its own (started; joined by the caller):
    ``result["value"]``, or the exception it raised as ``result["error"]`` for the test to look at."""

    def run() -> None:
        try:
            result["value"] = link.read(0x2400, 2)
        except Exception as exc:  # the test looks at it
            result["error"] = exc

    t = threading.Thread(target=run, daemon=True)
    t.start()
    return t


def assert_taken_first_as_host_late(link, result: dict, expected: object) -> None:
    """What :func:`ask_in_thread` got is ``expected``, taken on the first try: no time-out, retry or
    late reply, no try missed, one reply the host's reader saw late (its lateness measured)."""
    assert result.get("value") == expected and "error" not in result
    assert link.stats.timeouts == 0 and link.stats.retries == 0 and link.stats.late_replies == 0
    assert link.tries.host_late_replies == 1 and link.tries.host_late_max_s > 0
    assert all(n == 0 for n in link.tries.misses.values())


def wait_until(cond, timeout: float = HANG_S, what: str = "the condition", step=None) -> None:
    """Wait for ``cond()`` to hold (a condition that never comes fails the test after ``timeout``
    s); ``step()`` runs between polls (reading samples, say), else a short sleep."""
    import time

    end = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > end:
            raise AssertionError(f"{what} did not happen within {timeout:g} s")
        if step is not None:
            step()
        else:
            time.sleep(0.01)


def sample_index(batch):
    """Each sample's number since power-up, from its block time (200 Hz, no wrap)."""
    import numpy as np

    return batch.time_us.astype(np.int64) // 5000 - 1


def collect_from(link, first: int, n: int, timeout: float = HANG_S):
    """At least ``n`` samples numbered ``first`` or later since power-up (200 Hz, no time wrap);
    what came before is read and dropped."""
    import time

    from sinsbench.protocol.samples import SampleBatch

    out, got, end = [], 0, time.monotonic() + timeout
    while got < n:
        if time.monotonic() > end:
            raise AssertionError(f"only {got} of {n} samples from sample {first} in {timeout} s")
        b = link.read_samples(0.2)
        b = b[sample_index(b) >= first]
        out.append(b)
        got += len(b)
    return SampleBatch.concat(out)


TEST_HEARTBEAT_FACTOR = 10.0
"""Heartbeat periods without one before a test link counts it lost (the profile's is 3): the virtual
block's heartbeat producer shares two loaded cores with the host, and a 300 ms gap is no lost
block there. A stopped heartbeat is still seen, a second later."""


SHORT_SETTLE = {"motion_window_s": 2.0, "window_s": 5.0}
"""The shortest windows a profile may set for the settle, s: the motion detector's (shipped 10 s; the
settle takes two) and the temperature rate's (``[temperature] window_s``, shipped 20 s): the settle
then waits ~5 s of still data instead of 20 s. For tests whose point is neither the motion detector
nor the warm-up (a signal, a bus budget): 15 s of block time less per session (in real time, 15 s
of wall time)."""


def short_settle_profile(profile=None):
    """``profile`` (default: the shipped one) with :data:`SHORT_SETTLE`'s windows, for an in-process
    :class:`~sinsbench.session.runner.Session`."""
    from dataclasses import replace

    from sinsbench.files.device_profile import load_profile

    profile = profile or load_profile()
    return replace(
        profile,
        review=replace(profile.review, motion_window_s=SHORT_SETTLE["motion_window_s"]),
        temperature=replace(profile.temperature, window_s=SHORT_SETTLE["window_s"]),
    )


def generous_profile(folder, short_settle: bool = False) -> str:
    """A copy of the shipped device profile (beside its EDS, in ``folder``) whose reply timeouts are
    :data:`TEST_REPLY_TIMEOUT_S` and heartbeat factor :data:`TEST_HEARTBEAT_FACTOR`, for commands run
    against the virtual block (``--profile``); with ``short_settle`` also :data:`SHORT_SETTLE`."""
    import shutil
    from pathlib import Path

    from sinsbench.files.device_profile import load_profile

    prof = load_profile()
    folder = Path(folder)
    shutil.copy(prof.eds, folder / Path(prof.eds).name)
    ms = round(TEST_REPLY_TIMEOUT_S * 1e3)
    text = prof.path.read_text()
    values = {"reply_timeout_ms": ms, "sdo_timeout_ms": ms, "heartbeat_factor": TEST_HEARTBEAT_FACTOR}
    if short_settle:
        values.update(SHORT_SETTLE)
    for key, value in values.items():
        lines = [f"{key} = {value}" if ln.split("=")[0].strip() == key else ln for ln in text.splitlines()]
        text = "\n".join(lines) + "\n"
    path = folder / "sins-r1-test.toml"
    path.write_text(text)
    return str(path)


def short_settle_args(folder) -> list[str]:
    """``--profile`` with :func:`generous_profile`'s short-settle copy (in ``folder``), for a
    ``demo`` or ``countdown`` whose point is not the settle: ~5 s of still data, not 20 s."""
    return ["--profile", generous_profile(folder, short_settle=True)]


# --- isolation: under pytest-xdist, and beside the other runs on the machine -----------------
@pytest.fixture(autouse=True, scope="session")
def _own_lock_folder(tmp_path_factory: pytest.TempPathFactory) -> Iterator[None]:
    """The port and node locks (drivers/lock.py) of this run (this xdist worker) in a folder of its
    own, inherited by the processes the tests start: a lock a test takes never meets another
    run's. The machine-wide default folder is shared by every run on the machine, and a test
    whose key is fixed (python-can's configured default interface and channel) took the same lock
    file as that test in another worker or worktree, and one of them failed "port busy"."""
    old = os.environ.get("SINSBENCH_LOCK_DIR")
    os.environ["SINSBENCH_LOCK_DIR"] = str(tmp_path_factory.mktemp("locks"))
    yield
    if old is None:
        os.environ.pop("SINSBENCH_LOCK_DIR", None)
    else:
        os.environ["SINSBENCH_LOCK_DIR"] = old


# --- order: the long ones first, so that the two xdist workers end together -------------------
RUN_FIRST = (
    "test_history_store.py",  # one-worker groups (xdist_group): a group scheduled last runs alone
    "test_history_session.py",
    "test_replay_verify.py",
    "test_short_countdown_yardstick.py",  # a group: its blocks' sessions fitted once, on one worker
    "test_console_piped.py",
    "test_can_captures.py",
    "test_signals.py",  # real-time sessions in their own processes
    "test_accept_offline.py",
    "test_cli_walk.py",  # one child of ~13 s of CPU
    "test_batch_estimator.py",  # the bound Monte Carlos
    "test_session.py",
    "test_independent_block.py",
)
"""Modules run before the others (in this order), the rest in collection order: with the long
tests and the one-worker groups last, one worker ran on alone at the end of the run."""


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    rank = {name: i for i, name in enumerate(RUN_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(RUN_FIRST)))  # stable: a module stays together
