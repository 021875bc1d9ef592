"""The profile's EDS is the object dictionary of both links and of the virtual block.

The profile here is the shipped one with an EDS of a later firmware: one object more (0x2500, a
build number the block answers from its EDS default) and a parameter renamed. A link that read
the shipped EDS refuses 0x2500 itself ("no such object"); a CANopen block whose canopen node read
it aborts the SDO upload with 0x06020000. Both read the profile's file, so the value comes
through, on UART and on CANopen, through the CLI's own driver factory.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from sinsbench.files.device_profile import DeviceProfile, load_profile
from sinsbench.files.eds import default_eds

from .conftest import LINKS, open_link

BUILD = 20261213
RENAMED = "f_b X (firmware 2), m/s2"


def later_firmware_profile(folder: Path) -> DeviceProfile:
    """A copy of the shipped profile whose EDS (``sins-r1-fw2.eds``) has 0x2500 and a renamed 0x2300 sub 1."""
    shipped = load_profile()
    text = shipped.eds.read_text()
    assert "SupportedObjects=7\n1=0x2000" in text and "ParameterName=f_b X, m/s2\n" in text
    text = text.replace("[ManufacturerObjects]\nSupportedObjects=7\n", "[ManufacturerObjects]\nSupportedObjects=8\n")
    text = text.replace("7=0x2400\n", "7=0x2400\n8=0x2500\n", 1)
    text = text.replace("ParameterName=f_b X, m/s2\n", f"ParameterName={RENAMED}\n")
    text += (
        "\n[2500]\nParameterName=Firmware build\nObjectType=0x7\nDataType=0x0007\nAccessType=ro\n"
        f"DefaultValue={BUILD}\nPDOMapping=0\n"
    )
    (folder / "sins-r1-fw2.eds").write_text(text)
    toml = re.sub(r'(?m)^eds = "sins-r1\.eds"', 'eds = "sins-r1-fw2.eds"', shipped.path.read_text())
    assert 'eds = "sins-r1-fw2.eds"' in toml
    (folder / "sins-r1-fw2.toml").write_text(toml)
    return load_profile(folder / "sins-r1-fw2.toml")


@pytest.mark.parametrize("kind", LINKS)
def test_the_link_and_the_block_use_the_profiles_eds(kind: str, tmp_path: Path) -> None:
    profile = later_firmware_profile(tmp_path)
    assert profile.eds != default_eds()
    with open_link(kind, start=False, profile=profile) as (block, _server, link):
        assert link.od.eds_path == profile.eds and block.od.eds_path == profile.eds
        assert link.od.entry(0x2300, 1).name == RENAMED
        assert block.od.entry(0x2300, 1).name == RENAMED
        assert link.read(0x2500, 0) == BUILD  # CAN: through the block's canopen node, which knows 0x2500
        assert link.read(0x1018, 4) == block.serial  # and the rest as before
