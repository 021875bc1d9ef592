"""Each session writes the block's as-found and as-left DCF (CiA 306, written by canopen's
``export_od``) beside its TOML coefficient files, which a CANopen stack reads back into the values
the session saw."""

from __future__ import annotations

import json
from pathlib import Path

import canopen
import numpy as np
import pytest

from sinsbench.cli import main
from sinsbench.files.coefficient_file import coefficients_from_toml

from .conftest import short_settle_args

SHORT = ["--align-seconds", "12", "--stage-seconds", "12", "--mark-seconds", "1.2", "--settle-seconds", "2"]


@pytest.mark.slow
def test_a_session_leaves_as_found_and_as_left_dcfs(tmp_path: Path, capsys) -> None:
    rec = tmp_path / "r"
    assert main(["demo", "--yes", "--json", "--record", str(rec), *SHORT, *short_settle_args(tmp_path)]) == 0
    capsys.readouterr()
    meta = json.loads((rec / "meta.json").read_text())
    result = json.loads((rec / "result.json").read_text())
    ident = meta["identity"]
    found = canopen.import_od(str(rec / "as-found.dcf"))
    left = canopen.import_od(str(rec / "as-left.dcf"))
    for od in (found, left):  # [DeviceComissioning] and identity
        assert od.node_id == 0x20 and od.bitrate == 1_000_000
        assert f"serial {ident['serial']}" in od.comments  # [Comments]: the block and the record
        assert od[0x1018][4].value == ident["serial"] and od[0x1018][1].value == ident["vendor_id"]
        assert od[0x2000][1].value == ident["rate_hz"]
        assert od[0x1800][1].value == 0x1A0 and od[0x1A03][1].value == 0x20100710  # sequence, 16 bits
    before = coefficients_from_toml((rec / "coefficients-before.toml").read_text())
    after = coefficients_from_toml((rec / "coefficients-after.toml").read_text())
    assert [found[0x2100][s].value for s in range(1, 22)] == before.accel_od()
    assert [found[0x2200][s].value for s in range(1, 31)] == before.gyro_od()
    assert [left[0x2100][s].value for s in range(1, 22)] == after.accel_od()
    # 0x2300 as left: the corrections written and verified, applied; as found: none applied
    holds = result["written"]["block_holds"]
    assert result["written"]["block_holds_set"] == "new"
    got = [left[0x2300][s].value for s in range(1, 7)]
    assert np.array_equal(got, [*holds["f_b_m_s2"], *holds["g_b_rad_s"]])
    assert left[0x2300][8].value == 1 and found[0x2300][8].value == 0
    # 0x2400 was read as the session began: in as-found only
    assert found[0x2400][3].value == ident["coefficient_crc"]
    assert left[0x2400][3].value is None or left[0x2400][3].value == left[0x2400][3].default
