"""The one exception tree (:mod:`sinsbench.errors`) and the exit code each type maps to, by type.

The tree drawn in the module's docstring is held to the classes (every class documented, each
under its real base, with the exit code the CLI gives it), and the CLI is run on one instance of
every class: each ends as one ``error:`` line and its documented code, never a traceback.
"""

from __future__ import annotations

import importlib
import inspect
import io
import json
import pkgutil
import re
import subprocess
import sys
from argparse import Namespace
from pathlib import Path

import pytest
from rich.console import Console

import sinsbench
import sinsbench.drivers
from sinsbench import errors
from sinsbench.cli import _dispatch
from sinsbench.commands.common import error_exit
from sinsbench.errors import EXIT_LINK
from sinsbench.protocol import abort

from .conftest import LINKS, open_link, set_reply_timeout

ROOT = Path(__file__).resolve().parent.parent
_LINE = re.compile(r"^(?P<lead>[ │├└─]*)(?P<name>[A-Z]\w+)\s+(?:(?P<code>\d)\s+|base;)")


def _documented() -> dict[str, tuple[int | None, str | None]]:
    """The docstring's tree: class name → (exit code, name of the class drawn above it)."""
    text = errors.__doc__ or ""
    block = text.split("::", 1)[1].split("\n\n")[1]
    out: dict[str, tuple[int | None, str | None]] = {}
    stack: list[tuple[int, str]] = []
    for line in block.splitlines():
        m = _LINE.match(line)
        assert m, f"not a line of the tree: {line!r}"
        depth = len(m["lead"])
        while stack and stack[-1][0] >= depth:
            stack.pop()
        out[m["name"]] = (int(m["code"]) if m["code"] else None, stack[-1][1] if stack else None)
        stack.append((depth, m["name"]))
    return out


def _every_module() -> None:
    """Import every module of sinsbench and drivers, so that every exception class is defined."""
    for pkg in (sinsbench, sinsbench.drivers):
        for info in pkgutil.walk_packages(pkg.__path__, pkg.__name__ + "."):
            importlib.import_module(info.name)


def _tree() -> dict[str, type[errors.SinsbenchError]]:
    _every_module()
    found: dict[str, type[errors.SinsbenchError]] = {}
    todo: list[type[errors.SinsbenchError]] = [errors.SinsbenchError]
    while todo:
        cls = todo.pop()
        found[cls.__name__] = cls
        todo.extend(cls.__subclasses__())
    return found


def test_every_exception_class_of_the_project_is_in_the_tree() -> None:
    """No public exception class in sinsbench or drivers stands outside the tree (eight classes in
    six modules had no common base)."""
    _every_module()
    outside = []
    for name, mod in list(sys.modules.items()):
        if not (name == "sinsbench" or name.startswith(("sinsbench.", "drivers"))):
            continue
        for attr, obj in vars(mod).items():
            if (
                inspect.isclass(obj)
                and issubclass(obj, Exception)
                and obj.__module__ == name
                and not attr.startswith("_")
                and not issubclass(obj, errors.SinsbenchError)
            ):
                outside.append(f"{name}.{attr}")
    assert outside == []


def test_the_docstring_draws_the_tree_as_it_is() -> None:
    doc = _documented()
    tree = _tree()
    assert set(doc) == set(tree), "documented but not defined, or defined but not documented"
    for name, (_, parent) in doc.items():
        if parent is not None:
            assert tree[parent] in tree[name].__bases__, f"{name} is drawn under {parent}, not one of its bases"


def test_every_class_maps_to_its_documented_exit_code() -> None:
    doc = _documented()
    tree = _tree()
    for name, (code, _) in doc.items():
        if name == "SinsbenchError":
            assert code is None and error_exit(tree[name]) is None  # never raised itself
            continue
        assert code is not None, name
        found = error_exit(tree[name])
        assert found is not None and found[0] == code, f"{name}: exit {found} but documented {code}"


def _instance(cls: type[errors.SinsbenchError]) -> errors.SinsbenchError:
    """One instance of ``cls`` as its raise sites make it."""
    if issubclass(cls, abort.NoReplyError):
        return cls(0x2010, 8, "no reply within 50 ms after 3 tries")
    if issubclass(cls, abort.ParameterError):
        return cls(abort.READ_ONLY, 0x1018, 1)
    if issubclass(cls, errors.StreamStoppedError):
        return cls(5.0)
    if issubclass(cls, errors.RestartedError):
        return cls(3, 4)
    if cls.__name__ == "PoseNotReachedError":
        import numpy as np

        from sinsbench.estimators.dwells import PoseCheck

        planned, measured, miss = np.array([0.0, 0.0, 3.1416]), np.array([0.0, 0.0, -3.0543]), np.array([0, 0, 0.0873])
        return cls(1, "flipped", PoseCheck(1, planned, measured, miss, np.full(3, 0.003), 29.1, False))  # type: ignore[call-arg]
    if cls.__name__ == "PortBusyError":
        return cls("UART /dev/ttyUSB0", "PID 4242")  # type: ignore[call-arg]
    return cls(f"a {cls.__name__} raised by a command")


def test_the_cli_ends_every_error_as_one_message_and_its_code() -> None:
    """A command that raises any class of the tree exits with its documented code and one line;
    a LinkError that was not a failure to open (a CAN bus error during ``status``, say) ended in a
    traceback."""
    doc = _documented()
    for name, cls in _tree().items():
        if name == "SinsbenchError":
            continue
        exc = _instance(cls)

        def run(_args: Namespace, _out: Console, exc: Exception = exc) -> int:
            raise exc

        buf = io.StringIO()
        err = Console(file=buf, width=400, color_system=None)
        code = _dispatch(Namespace(run=run), Console(file=io.StringIO()), err)
        lines = buf.getvalue().strip().splitlines()
        assert code == doc[name][0], name
        assert len(lines) == 1 and lines[0].startswith("error: ") and str(exc) in lines[0], (name, lines)


def test_a_bug_is_not_taken_for_an_expected_failure() -> None:
    def run(_args: Namespace, _out: Console) -> int:
        raise KeyError("a bug")

    with pytest.raises(KeyError):
        _dispatch(Namespace(run=run), Console(file=io.StringIO()), Console(file=io.StringIO()))


def test_the_old_names_are_the_tree_s_classes() -> None:
    from sinsbench.commands.common import LinkUnavailableError
    from sinsbench.drivers.base import LinkError as BaseLinkError
    from sinsbench.drivers.lock import PortBusyError
    from sinsbench.files.tomlcheck import ConfigError
    from sinsbench.session.identity import WrongDeviceError
    from sinsbench.session.replay import RecordError, RecordMissingError
    from sinsbench.session.runner import SessionAborted
    from sinsbench.session.writeback import RestartedError, VerifyError

    assert (BaseLinkError, LinkUnavailableError, ConfigError, WrongDeviceError) == (
        errors.LinkError,
        errors.LinkUnavailableError,
        errors.ConfigError,
        errors.WrongDeviceError,
    )
    assert (RecordError, RecordMissingError, SessionAborted, RestartedError, VerifyError) == (
        errors.RecordError,
        errors.RecordMissingError,
        errors.SessionAborted,
        errors.RestartedError,
        errors.VerifyError,
    )
    assert issubclass(PortBusyError, errors.LinkUnavailableError)
    # the ValueError families stay ValueErrors: code that catches ValueError still catches them
    assert all(issubclass(c, ValueError) for c in (ConfigError, RecordError, errors.UsageError))


@pytest.mark.parametrize("kind", [k for k in LINKS if k in ("uart-pty", "can-virtual")])
def test_a_silent_block_is_a_no_reply_link_error_with_the_timeout_code(kind: str) -> None:
    """No reply is a link error of its own type (still a ParameterError carrying 0x05040000, so
    code that reads the abort code keeps working)."""
    with open_link(kind, start=False) as (block, _server, link):
        block.faults.silent = True
        set_reply_timeout(link, 0.2)
        with pytest.raises(abort.NoReplyError) as info:
            link.read(0x1008, 0)
    exc = info.value
    assert isinstance(exc, errors.LinkError) and isinstance(exc, abort.ParameterError)
    assert (exc.code, exc.index, exc.sub) == (abort.TIMEOUT, 0x1008, 0)
    assert error_exit(exc) == (EXIT_LINK, "the block refused or did not answer: ")


@pytest.mark.slow
def test_a_block_that_stops_streaming_is_a_link_error_without_a_made_up_abort_code() -> None:
    """The session's "stopped streaming" was a ParameterError with the SDO time-out code on
    0x2010 sub 0: no such request was ever sent, so the message named an abort code and an object
    that were not there."""
    from sinsbench.files.device_profile import load_profile
    from sinsbench.session.runner import Session
    from sinsbench.sim.scenarios import load_scenario

    from .test_session import SHORT, ZERO

    with open_link("can-virtual", start=False) as (block, _server, link):
        s = Session(link, load_profile(), load_scenario("quiet").spec.site, SHORT)

        def hook(ev: dict) -> None:
            if ev.get("event") == "phase" and ev.get("phase") == "stage 1":
                block.faults.silent = True

        s.on_event = hook
        result = s.run()
        held = (list(block.prelaunch), block.apply)
    assert result.status == "link-error"
    assert result.message.startswith("the block stopped streaming (no sample for 5 s); nothing was written")
    assert "abort code" not in result.message and "0x2010" not in result.message
    assert held == (ZERO, 0)


def test_the_link_options_read_no_simulator_module() -> None:
    """The countdown's site is read by the file layer: the options every command shares import
    nothing of the simulator (the site loader lived in the simulation-scenario module)."""
    code = (
        "import sys, json\nimport sinsbench.commands.common\n"
        "print(json.dumps(sorted(m for m in sys.modules if m.startswith('sinsbench.sim'))))"
    )
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert p.returncode == 0, p.stderr
    assert json.loads(p.stdout.strip().splitlines()[-1]) == []


def test_a_write_answered_with_a_value_is_a_bad_frame_not_an_abort_code() -> None:
    """A UART block that answers a WRITE with a VALUE frame broke the protocol: a BadFrameError (a
    link error), not a ParameterError with the general abort code 0x08000000 it never sent. The
    block here is a real pseudo-terminal whose far end answers every request with a VALUE."""
    import os
    import threading

    from sinsbench.drivers.uart import UartLink
    from sinsbench.protocol.uart_framing import FrameParser, encode_value

    master, slave = os.openpty()
    stop = threading.Event()

    def peer() -> None:
        parser = FrameParser()
        while not stop.is_set():
            try:
                data = os.read(master, 4096)
            except OSError:
                return
            for f in parser.feed(data)[1]:
                tag, index, sub = f.address()
                os.write(master, encode_value(tag, index, sub, f.body or b"\0\0\0\0"))

    t = threading.Thread(target=peer, daemon=True)
    t.start()
    link = UartLink(os.ttyname(slave), reply_timeout=2.0, reconnect_s=0.0)
    link.open()
    try:
        with pytest.raises(errors.BadFrameError, match="0x2300 sub 1: the block answered a WRITE with a VALUE"):
            link.write(0x2300, 1, 0.0)
    finally:
        stop.set()
        link.close()
        os.close(slave)
        os.close(master)
        t.join(5)
    assert error_exit(errors.BadFrameError("x")) == (EXIT_LINK, "")


@pytest.mark.slow
@pytest.mark.parametrize("kind", [k for k in LINKS if k in ("uart-pty", "can-virtual")])
def test_a_store_the_block_never_confirms_nor_answers_after_is_a_no_reply(kind: str) -> None:
    """The block goes silent right after it took a store: whether the store landed cannot be read
    back, and that is a no reply (a NoReplyError carrying 0x05040000), not a refusal."""
    with open_link(kind, start=False) as (block, _server, link):
        if kind.startswith("uart"):
            link.stop_stream()
        set_reply_timeout(link, 0.3)
        block.faults.after_write.append((1, lambda b: setattr(b.faults, "silent", True)))
        with pytest.raises(abort.NoReplyError, match="the store was not confirmed and the block does not answer"):
            link.store()
    assert (info := error_exit(abort.NoReplyError(0x1010, 1))) is not None and info[0] == EXIT_LINK


def test_an_exit_code_is_stated_once_on_its_class() -> None:
    """The code is the class attribute (a family's, inherited); the CLI's table holds only Python's
    own exceptions, so no class of the tree has its code written in a second place."""
    from sinsbench.commands.common import ERROR_EXITS

    doc = _documented()
    for name, cls in _tree().items():
        assert cls.exit_code == doc[name][0], name
    assert not any(issubclass(t, errors.SinsbenchError) for t in ERROR_EXITS)
    assert error_exit(ValueError("x")) == (errors.EXIT_USAGE, "")
    assert error_exit(errors.WrongDeviceError("x")) == (errors.EXIT_BLOCK, "wrong device: ")
