"""A session that ends in identify still leaves a record with its ``meta.json``: what ran (link,
profile, site, configuration), the identity null, the result's status; the commands that read
records (``records``, ``history import``, ``replay``) take it without a traceback."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from sinsbench.cli import main
from sinsbench.errors import EXIT_LINK, EXIT_OK, EXIT_REPLAY
from tests.test_independent_block import countdown, shipped


def test_a_link_error_during_identify_leaves_a_record_with_meta(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    # replies later than the ICD's reply window: the first request of identify fails after its tries
    spec = shipped(seed=3)
    rc, result, _block = countdown(capsys, tmp_path, "uart", spec, link_knobs={"late_replies_s": 0.08}, icd_window=True)
    assert rc == EXIT_LINK and result["status"] == "link-error"
    folder = tmp_path / "record-uart"
    meta = json.loads((folder / "meta.json").read_text(encoding="utf-8"))
    assert meta["identity"] is None and meta["link"]["kind"] == "uart"
    assert meta["config"]["stages"] >= 1
    assert meta["site"]["latitude_rad"] == pytest.approx(math.radians(spec.lat_deg))
    assert json.loads((folder / "result.json").read_text(encoding="utf-8"))["status"] == "link-error"
    assert main(["records", "--dir", str(tmp_path), "--json"]) == EXIT_OK
    listed = json.loads(capsys.readouterr().out)
    assert [r["status"] for r in listed] == ["link-error"]
    assert main(["replay", str(folder)]) == EXIT_REPLAY  # nothing to replay, said as a refusal
    assert main(["history", "--history", str(tmp_path / "h.sqlite"), "import", str(folder)]) in (EXIT_OK, 3)
    assert "Traceback" not in capsys.readouterr().err
