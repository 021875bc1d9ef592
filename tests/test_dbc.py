"""The shipped DBC (``profiles/sins-r1.dbc``): what the EDS gives, and cantools decodes a capture
with it into the samples the driver read."""

from __future__ import annotations

from pathlib import Path

import can
import numpy as np
import pytest

from sinsbench.files.dbc import dbc_text, default_dbc, main
from sinsbench.session.records import RecordWriter
from tests.conftest import collect, open_link

cantools = pytest.importorskip("cantools")


def test_the_shipped_dbc_is_what_the_eds_gives() -> None:
    assert default_dbc().read_text(encoding="utf-8") == dbc_text()
    assert main(["--check"]) == 0


def test_check_mode_finds_a_stale_dbc(tmp_path: Path, capsys) -> None:
    stale = tmp_path / "x.dbc"
    stale.write_text(dbc_text().replace("TPDO4: 8", "TPDO4: 6"))
    assert main(["--check", "--out", str(stale)]) == 1
    assert "is not what" in capsys.readouterr().err
    assert main(["--out", str(stale)]) == 0 and main(["--check", "--out", str(stale)]) == 0


def test_another_node_id_moves_the_cob_ids() -> None:
    db = cantools.database.load_string(dbc_text(node_id=0x21), database_format="dbc")
    assert sorted(m.frame_id for m in db.messages) == [0x1A1, 0x2A1, 0x3A1, 0x4A1]


def test_cantools_decodes_a_capture_into_the_drivers_samples(tmp_path: Path) -> None:
    """A capture of the virtual block (real virtual bus, real canopen stack), decoded by cantools
    with the shipped DBC alone, frame by frame (TPDO4 closes a sample), gives the counts the link
    read, and in SI the counts times the LSBs."""
    db = cantools.database.load_file(str(default_dbc()))
    rec = RecordWriter(tmp_path)
    with open_link("can-virtual") as (_block, _server, link):
        link.start_capture(rec.open_capture("canopen"))
        live = collect(link, 150)
        link.remove_listener(rec.can_logger)
        rec.close()
        layout_cobs = sorted(p.cob_id for p in link.layout)
    assert layout_cobs == sorted(m.frame_id for m in db.messages)  # the block maps what the EDS says
    ids = {m.frame_id for m in db.messages}
    rows: list[dict[str, float]] = []
    si: list[dict[str, float]] = []
    partial: dict[str, float] = {}
    partial_si: dict[str, float] = {}
    for msg in can.LogReader(str(rec.capture_path)):
        if msg.arbitration_id not in ids:
            continue
        partial.update(db.decode_message(msg.arbitration_id, bytes(msg.data), scaling=False))
        partial_si.update(db.decode_message(msg.arbitration_id, bytes(msg.data)))
        if db.get_message_by_frame_id(msg.arbitration_id).name == "TPDO4":
            if len(partial) == 9:
                rows.append(partial)
                si.append(partial_si)
            partial, partial_si = {}, {}
    n = len(live)
    assert len(rows) >= n
    seq = np.array([r["Sequence_counter"] for r in rows[:n]])
    t_us = np.array([r["Block_time_us"] for r in rows[:n]])
    dv = np.array([[r[f"dv_{a}"] for a in "XYZ"] for r in rows[:n]])
    dth = np.array([[r[f"dth_{a}"] for a in "XYZ"] for r in rows[:n]])
    status = np.array([r["Status_word"] for r in rows[:n]])
    assert np.array_equal(seq, live.seq) and np.array_equal(t_us, live.time_us)
    assert np.array_equal(dv, live.dv) and np.array_equal(dth, live.dth)
    assert np.array_equal(status, live.status)
    dv_si = np.array([[r[f"dv_{a}"] for a in "XYZ"] for r in si[:n]])
    np.testing.assert_allclose(dv_si, live.dv * 1e-6, rtol=1e-12, atol=0)
    assert np.abs(dv_si).max() > 1e-4  # a real Δv (g × 5 ms ≈ 0.049 m/s on the vertical axis)
