"""``sinsbench sim --link canopen --slcan --json``: one JSON object on stdout, as the other sim
modes print (where the block is, its site and pose, the countdown options that fit it), and the
link it names reaches the block from this process through python-can's slcan driver."""

from __future__ import annotations

import json
import subprocess
import sys

from sinsbench.commands.common import make_link
from sinsbench.files.device_profile import load_profile
from sinsbench.link import LinkAddress

from .conftest import TEST_REPLY_TIMEOUT_S


def test_sim_slcan_json_names_a_link_that_reaches_the_block() -> None:
    cmd = [sys.executable, "-m", "sinsbench.cli", "sim", "--link", "canopen", "--slcan", "--json", "--seconds", "120"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert proc.stdout is not None
    try:
        told = json.loads(proc.stdout.readline())
        where = (told["kind"], told["interface"], told["node_id"], told["bitrate"])
        assert where == ("canopen", "slcan", 32, 1_000_000)
        assert told["channel"].startswith("/dev/pts/") and told["scenario"] == "quiet" and told["up_axis"] == "+X"
        opts = told["countdown"]
        assert opts[:10] == ["--link", "canopen", "--interface", "slcan", "--channel", told["channel"],
                             "--node-id", "32", "--bitrate", "1000000"]  # fmt: skip
        assert opts[10:12] == ["--bus-kwargs", "sleep_after_open=0"]  # a pty is no USB adapter to wait for
        assert opts[opts.index("--history") + 1] == told["history"]
        assert told["history"].endswith("virtual-history.sqlite")  # the virtual blocks' history, not the fleet's
        address = LinkAddress("canopen", interface="slcan", channel=told["channel"], bitrate=told["bitrate"])
        link = make_link(address, load_profile(), sdo_timeout=TEST_REPLY_TIMEOUT_S, sleep_after_open=0)
        link.open()
        try:
            assert link.identity().name == "SINS-R1"
        finally:
            link.close()
    finally:
        proc.terminate()
        rest, err = proc.communicate(timeout=30)
    assert rest == "", rest  # the object was all it printed
    assert "Traceback" not in err
