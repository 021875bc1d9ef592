"""The shipped DBC (``profiles/sins-r1.dbc``): what the EDS gives, and cantools decodes a capture
with it into the samples the driver read, the status bits, the SDO replies and the heartbeats."""

from __future__ import annotations

import struct
from pathlib import Path

import can
import cantools
import numpy as np
import pytest

from sinsbench.files.dbc import STATUS_RESERVED_SIGNAL, STATUS_SIGNALS, dbc_text, default_dbc, main
from sinsbench.session.records import RecordWriter
from tests.conftest import collect, open_link


def test_the_shipped_dbc_is_what_the_eds_gives() -> None:
    assert default_dbc().read_text(encoding="utf-8") == dbc_text()
    assert main(["--check"]) == 0


def test_check_mode_finds_a_stale_dbc(tmp_path: Path, capsys) -> None:
    stale = tmp_path / "x.dbc"
    stale.write_text(dbc_text().replace("TPDO4: 8", "TPDO4: 6"))
    assert main(["--check", "--out", str(stale)]) == 1
    assert "is not what" in capsys.readouterr().err
    assert main(["--out", str(stale)]) == 0 and main(["--check", "--out", str(stale)]) == 0


def test_another_node_id_moves_every_cob_id() -> None:
    """The node-ID is a parameter: TPDOs, SDOs and the heartbeat all move with it."""
    for node in (0x20, 0x21, 0x7F):
        db = cantools.database.load_string(dbc_text(node_id=node), database_format="dbc")
        got = {m.name: m.frame_id for m in db.messages}
        want = {"TPDO1": 0x180, "TPDO2": 0x280, "TPDO3": 0x380, "TPDO4": 0x480}
        want |= {"SDO_response": 0x580, "SDO_request": 0x600, "Heartbeat": 0x700}
        assert got == {name: base + node for name, base in want.items()}


def status_word(row: dict[str, float]) -> int:
    """The 16-bit status word from its decoded bit signals."""
    word = int(row[STATUS_RESERVED_SIGNAL]) << 8
    for bit, name in STATUS_SIGNALS.items():
        word |= bit * int(row[name])
    return word


@pytest.mark.parametrize("word", [*(1 << k for k in range(16)), 0x00C5, 0xFFFF])
def test_each_status_bit_is_its_own_signal(word: int) -> None:
    """A TPDO4 with a known status word decodes into exactly its bits, and encodes back to it."""
    db = cantools.database.load_file(str(default_dbc()))
    frame = struct.pack("<HHI", 0x1234, word, 56_789)
    row = db.decode_message("TPDO4", frame)
    assert status_word(row) == word and row["Sequence_counter"] == 0x1234 and row["Block_time_us"] == 56_789
    set_bits = {name for bit, name in STATUS_SIGNALS.items() if word & bit}
    assert {name for name in STATUS_SIGNALS.values() if row[name]} == set_bits
    assert db.encode_message("TPDO4", row) == frame


def test_cantools_decodes_a_capture_into_the_drivers_samples(tmp_path: Path) -> None:
    """A capture of the virtual block (real virtual bus, real canopen stack), decoded by cantools
    with the shipped DBC alone, frame by frame (TPDO4 closes a sample), gives the counts the link
    read, and in SI the counts times the LSBs."""
    db = cantools.database.load_file(str(default_dbc()))
    rec = RecordWriter(tmp_path)
    with open_link("can-virtual") as (_block, _server, link):
        link.start_capture(rec.open_capture("canopen"))
        live = collect(link, 150)
        rate = link.read(0x2000, 1)  # one SDO upload on the capture
        link.remove_listener(rec.can_logger)
        rec.close()
        layout_cobs = sorted(p.cob_id for p in link.layout)
    assert layout_cobs == sorted(m.frame_id for m in db.messages if m.name.startswith("TPDO"))  # as the EDS maps
    ids = {m.frame_id for m in db.messages if m.name.startswith("TPDO")}
    sdo = db.get_message_by_name("SDO_response").frame_id
    heartbeat = db.get_message_by_name("Heartbeat").frame_id
    replies: list[dict[str, float]] = []
    states: list[str] = []
    rows: list[dict[str, float]] = []
    si: list[dict[str, float]] = []
    partial: dict[str, float] = {}
    partial_si: dict[str, float] = {}
    for msg in can.LogReader(str(rec.capture_path)):
        if msg.arbitration_id == sdo:
            replies.append(db.decode_message(sdo, bytes(msg.data)))
        elif msg.arbitration_id == heartbeat:
            states.append(str(db.decode_message(heartbeat, bytes(msg.data))["NMT_state"]))
        if msg.arbitration_id not in ids:
            continue
        partial.update(db.decode_message(msg.arbitration_id, bytes(msg.data), scaling=False))
        partial_si.update(db.decode_message(msg.arbitration_id, bytes(msg.data)))
        if db.get_message_by_frame_id(msg.arbitration_id).name == "TPDO4":
            if len(partial) == 8 + len(STATUS_SIGNALS) + 1:  # dv, dth, sequence, time; status bits
                rows.append(partial)
                si.append(partial_si)
            partial, partial_si = {}, {}
    n = len(live)
    # the capture starts on a stream already flowing: its first whole sample may be one the link had
    # read before `collect` began, so the two line up on the link's first sample's counter
    first = [r["Sequence_counter"] for r in rows].index(int(live.seq[0]))
    rows, si = rows[first:], si[first:]
    assert len(rows) >= n
    seq = np.array([r["Sequence_counter"] for r in rows[:n]])
    t_us = np.array([r["Block_time_us"] for r in rows[:n]])
    dv = np.array([[r[f"dv_{a}"] for a in "XYZ"] for r in rows[:n]])
    dth = np.array([[r[f"dth_{a}"] for a in "XYZ"] for r in rows[:n]])
    status = np.array([status_word(r) for r in rows[:n]])
    assert np.array_equal(seq, live.seq) and np.array_equal(t_us, live.time_us)
    assert np.array_equal(dv, live.dv) and np.array_equal(dth, live.dth)
    assert np.array_equal(status, live.status)
    dv_si = np.array([[r[f"dv_{a}"] for a in "XYZ"] for r in si[:n]])
    np.testing.assert_allclose(dv_si, live.dv * 1e-6, rtol=1e-12, atol=0)
    assert np.abs(dv_si).max() > 1e-4  # a real Δv (g × 5 ms ≈ 0.049 m/s on the vertical axis)
    # the SDO upload of the rate: an expedited reply (0x4B: 2 bytes) of 0x2000 sub 1
    assert {"SDO_command": 0x4B, "SDO_index": 0x2000, "SDO_subindex": 1, "SDO_data": rate} in replies
    assert states and set(states) == {"operational"}  # the heartbeat while the TPDOs stream
