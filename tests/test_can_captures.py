"""CAN captures in every format python-can's ``can.Logger`` writes and ``can.LogReader`` reads,
chosen by the file's suffix, checked by round trip rather than trusted: python-can's
BLF and ASC writers have had timestamp bugs.

One stream from the virtual block over a real python-can virtual bus and the canopen stack is
written to every format at once (one listener hands each frame to all the writers and keeps it);
each file is read back and compared with the frames as they were on the bus: the same frames in
the same order, identifiers and data bit-exact, timestamps within the format's resolution:

======== ============================================================================
format   timestamps as read back
======== ============================================================================
log      absolute, 6 decimals: within 1 µs
asc      relative to the start of the measurement, 6 decimals: differences within 1 µs
blf      absolute, 1 ns: within 1 µs (a double at 1.7e9 s is itself 0.24 µs)
trc      absolute (TRC 2.1: start time + offsets in ms with 3 decimals): within 1 µs
csv      absolute, every digit: exactly
mf4      absolute (asammdf; skipped when it is not installed): within 1 µs
======== ============================================================================

and the ``.gz`` variants as their text formats. The decoded samples are the ones the link read.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import can
import numpy as np
import pytest

from sinsbench.cli import main
from sinsbench.session.records import CAN_CAPTURE_FORMATS, RecordWriter
from sinsbench.session.replay import decode_capture
from tests.conftest import collect, open_link, short_settle_args

# One worker (--dist loadgroup): the module's captures are made once, not once per xdist worker.
pytestmark = pytest.mark.xdist_group("can-captures")

HAVE_ASAMMDF = __import__("importlib.util").util.find_spec("asammdf") is not None
FORMATS = [pytest.param(f, marks=pytest.mark.skipif(not HAVE_ASAMMDF, reason="asammdf not installed")) if f == "mf4"
           else f for f in CAN_CAPTURE_FORMATS]  # fmt: skip
TOLERANCE_S = {"csv": 0.0}
"""Largest timestamp difference allowed after the round trip, s (default 1 µs)."""
RELATIVE = {"asc", "asc.gz"}
"""Formats whose reader gives timestamps relative to the start of the measurement."""


class Tee(can.Listener):
    """Hands each frame to every writer and keeps it: the truth the files are compared with."""

    def __init__(self, writers: list[Any]) -> None:
        self.writers = writers
        self.frames: list[can.Message] = []

    def on_message_received(self, msg: can.Message) -> None:
        self.frames.append(msg)
        for w in self.writers:
            w.on_message_received(msg)


@pytest.fixture(scope="module")
def captures(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    formats = [f for f in CAN_CAPTURE_FORMATS if f != "mf4" or HAVE_ASAMMDF]
    root = tmp_path_factory.mktemp("captures")
    records = {f: RecordWriter(root / f.replace(".", "-")) for f in formats}
    writers = {f: r.open_capture("canopen", f) for f, r in records.items()}
    tee = Tee(list(writers.values()))
    with open_link("can-virtual") as (_block, _server, link):
        link.start_capture(tee)
        live = collect(link, 100)  # 400 TPDOs, and heartbeats
        link.remove_listener(tee)
        layout = [p.to_dict() for p in link.layout]
    for r in records.values():
        r.close()
    return {"records": records, "frames": list(tee.frames), "live": live, "layout": layout}


@pytest.mark.parametrize("fmt", FORMATS)
def test_a_capture_round_trips_bit_exact(captures: dict[str, Any], fmt: str) -> None:
    path = captures["records"][fmt].capture_path
    assert path.name == f"capture.{fmt}"
    sent: list[can.Message] = captures["frames"]
    back = list(can.LogReader(str(path)))
    assert len(sent) > 400
    assert len(back) == len(sent), f"{fmt}: {len(back)} frames read back of {len(sent)} written"
    for i, (a, b) in enumerate(zip(sent, back, strict=True)):
        got = (b.arbitration_id, b.is_extended_id, bytes(b.data))
        assert got == (a.arbitration_id, a.is_extended_id, bytes(a.data)), f"{fmt}: frame {i} differs"
    t_sent = np.array([m.timestamp for m in sent])
    t_back = np.array([m.timestamp for m in back])
    if fmt in RELATIVE:
        t_sent, t_back = t_sent - t_sent[0], t_back - t_back[0]
    worst = float(np.max(np.abs(t_back - t_sent)))
    assert worst <= TOLERANCE_S.get(fmt, 1e-6), f"{fmt}: a timestamp is off by {worst * 1e6:.3f} µs"


@pytest.mark.parametrize("fmt", FORMATS)
def test_the_samples_decoded_from_any_format_are_the_links(captures: dict[str, Any], fmt: str) -> None:
    got = decode_capture(captures["records"][fmt].capture_path, captures["layout"])
    live = captures["live"]
    n = len(live)
    assert len(got) >= n
    for name in ("seq", "time_us", "dv", "dth", "status"):
        assert np.array_equal(getattr(got, name)[:n], getattr(live, name)), name


SHORT = ["--align-seconds", "12", "--stage-seconds", "12", "--mark-seconds", "1.2", "--settle-seconds", "2"]


@pytest.mark.slow
@pytest.mark.parametrize("fmt", ["blf", "asc"])
def test_a_session_captured_as_blf_or_asc_replays_bit_exact(tmp_path: Path, capsys, fmt: str) -> None:
    rec = tmp_path / "r"
    argv = ["--record", str(rec), "--capture-format", fmt, *SHORT, *short_settle_args(tmp_path)]
    assert main(["demo", "--yes", "--json", *argv]) == 0
    capsys.readouterr()
    result = json.loads((rec / "result.json").read_text())
    assert result["capture"]["file"] == f"capture.{fmt}"
    assert main(["replay", str(rec), "--json"]) == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out.get("identical") is True, out


@pytest.mark.parametrize(
    ("argv", "said"),
    [
        (["--capture-format", "pcap"], "not one of log, asc, blf"),
        (["--capture-format", "blf.gz"], "BLF compresses itself"),
        (["--link", "uart", "--capture-format", "asc"], "a UART capture is the raw bytes"),
    ],
)
def test_a_capture_format_that_cannot_be_is_refused_before_anything_runs(
    tmp_path: Path, capsys, argv: list[str], said: str
) -> None:
    assert main(["demo", "--yes", "--json", "--record", str(tmp_path / "r"), *argv]) == 2
    assert said in capsys.readouterr().err
    assert not (tmp_path / "r").exists()


@pytest.mark.skipif(HAVE_ASAMMDF, reason="asammdf is installed")
def test_mf4_without_asammdf_says_what_to_install(tmp_path: Path, capsys) -> None:
    assert main(["demo", "--yes", "--json", "--record", str(tmp_path / "r"), "--capture-format", "mf4"]) == 2
    assert "pip install 'sinsbench[mf4]'" in capsys.readouterr().err


def test_the_bulk_log_parse_reads_what_python_can_reads(tmp_path: Path) -> None:
    """The .log capture parsed in bulk gives the frames python-can's own reader gives: standard
    and extended IDs, short and empty payloads; remote and error frames left out by both."""
    from sinsbench.session.replay import _log_frames, _reader_frames

    rng = np.random.default_rng(4)
    msgs = []
    for k in range(300):
        n = int(rng.integers(0, 9))
        msgs.append(
            can.Message(
                timestamp=1000.0 + k * 1e-3,
                arbitration_id=int(rng.choice([0x1A0, 0x2A0, 0x4A0, 0x7A0, 0x18FF1A0])),
                is_extended_id=k % 17 == 0,
                data=bytes(rng.integers(0, 256, n).astype(np.uint8)),
            )
        )
    msgs.append(can.Message(timestamp=2000.0, arbitration_id=0x1A0, is_remote_frame=True, dlc=8))
    msgs.append(can.Message(timestamp=2000.1, is_error_frame=True))
    path = tmp_path / "capture.log"
    with can.Logger(str(path)) as log:
        for m in msgs:
            log.on_message_received(m)
    bulk, reader = _log_frames(path), _reader_frames(path)
    assert bulk is not None
    for a, b in zip(bulk, reader, strict=True):
        assert np.array_equal(a, b)
    assert bulk[0].size == 300
