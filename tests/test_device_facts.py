"""One source for each device fact: the EDS and the device profile; everything else reads them.

A scan of the code for the object indices and the LSBs written as literals, every profile field
read by something, and profiles whose EDS differs from the shipped one (another corrections
index, a tighter range, another TPDO grouping) honoured end to end over real links, or refused
naming the file and the key.
"""

from __future__ import annotations

import ast
import dataclasses
import os
import re
from pathlib import Path

import numpy as np
import pytest

from sinsbench.core.coefficients import Corrections
from sinsbench.files.device_profile import DeviceProfile, load_profile
from sinsbench.files.tomlcheck import ConfigError
from sinsbench.protocol import abort
from sinsbench.protocol.abort import ParameterError

from .conftest import TEST_REPLY_TIMEOUT_S, collect

REPO = Path(__file__).resolve().parent.parent
CODE = [p for root in ("sinsbench", "drivers") for p in sorted((REPO / root).rglob("*.py"))]
LOADERS = {"sinsbench/protocol/od.py", "sinsbench/files/device_profile.py"}
"""The EDS loader and the profile loader: the only modules that may write an object index."""
WIRE = {"sinsbench/protocol/od.py", "sinsbench/protocol/pdo.py", *LOADERS}
"""The wire-protocol modules (and the loaders): the only ones that may name a CiA 301 communication
object (the profile loader bounds an index key by 0x1000)."""
NOT_AN_OBJECT = {("sinsbench/protocol/crc.py", 0x1021)}
"""Hex literals in 0x1000–0x1FFF that are no object index (the CRC-16/CCITT polynomial)."""


def _literals(path: Path) -> list[tuple[int, int, str]]:
    """(line, value, source text) of every int literal written in hex."""
    text = path.read_text(encoding="utf-8")
    lines = [ln.encode("utf-8") for ln in text.splitlines()]  # the offsets count UTF-8 bytes
    out = []
    for node in ast.walk(ast.parse(text)):
        if isinstance(node, ast.Constant) and type(node.value) is int and node.end_lineno == node.lineno:
            # what ast.get_source_segment gives, without its split of the whole file per literal
            src = lines[node.lineno - 1][node.col_offset : node.end_col_offset].decode("utf-8")
            if src.lower().startswith("0x"):
                out.append((node.lineno, node.value, src))
    return out


def test_no_object_index_is_written_outside_the_eds_the_profile_and_their_loaders() -> None:
    manufacturer, communication = [], []
    for path in CODE:
        rel = path.relative_to(REPO).as_posix()
        for line, value, src in _literals(path):
            if 0x2000 <= value <= 0x24FF and rel not in LOADERS:
                manufacturer.append(f"{rel}:{line}: {src}")
            if 0x1000 <= value <= 0x1FFF and rel not in WIRE and (rel, value) not in NOT_AN_OBJECT:
                communication.append(f"{rel}:{line}: {src}")
    assert not manufacturer, "manufacturer object indices outside the profile's [objects]: " + ", ".join(manufacturer)
    assert not communication, "CiA 301 objects outside protocol/od.py, pdo.py: " + ", ".join(communication)


def test_the_scan_sees_a_literal_index() -> None:
    """The scan above is not blind: it finds the literals the code had before (main: 61)."""
    sample = REPO / "tests" / "independent_block" / "block.py"  # a block written from the ICD alone
    assert any(0x2000 <= v <= 0x24FF for _, v, _ in _literals(sample))


def test_no_lsb_is_written_outside_the_eds_and_the_profile() -> None:
    """No name, keyword or default that says LSB is bound to a number written in the code."""
    hits = []

    def lsb(name: str | None) -> bool:
        return name is not None and "lsb" in name.lower()

    def number(node: ast.AST | None) -> bool:
        return isinstance(node, ast.Constant) and type(node.value) in (int, float)

    for path in CODE:
        rel = path.relative_to(REPO).as_posix()
        if rel in LOADERS:
            continue
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Assign) and number(node.value):
                names = [t.id if isinstance(t, ast.Name) else getattr(t, "attr", None) for t in node.targets]
                hits += [f"{rel}:{node.lineno}" for n in names if lsb(n)]
            elif isinstance(node, ast.AnnAssign) and number(node.value):
                t = node.target
                if lsb(t.id if isinstance(t, ast.Name) else getattr(t, "attr", None)):
                    hits.append(f"{rel}:{node.lineno}")
            elif isinstance(node, ast.keyword) and lsb(node.arg) and number(node.value):
                hits.append(f"{rel}:{node.value.lineno}")
            elif isinstance(node, ast.arguments):
                args = node.posonlyargs + node.args
                for a, d in zip(args[len(args) - len(node.defaults) :], node.defaults, strict=True):
                    if lsb(a.arg) and number(d):
                        hits.append(f"{rel}:{d.lineno}")
    assert not hits, "LSBs written in the code: " + ", ".join(hits)


def test_every_profile_field_is_read_by_something() -> None:
    """A field the loader parses and nothing reads is a second, silent copy of a fact."""
    code = "\n".join(p.read_text(encoding="utf-8") for p in CODE if not p.name == "device_profile.py")
    through = {"preop_only": "is_preop_only"}  # read through the profile's own method
    unread = [
        f.name
        for f in dataclasses.fields(DeviceProfile)
        if not re.search(rf"\.{through.get(f.name, f.name)}\b", code)
    ]
    assert not unread, f"profile fields nobody reads: {unread}"


# --- profiles whose EDS is not the shipped one -------------------------------------------------
SHIPPED = load_profile()


def _copy(tmp_path: Path, eds_edit=None, toml_edit=None) -> Path:
    """The shipped profile and EDS in ``tmp_path``, edited."""
    eds = SHIPPED.eds.read_text(encoding="utf-8")
    toml = SHIPPED.path.read_text(encoding="utf-8")
    (tmp_path / SHIPPED.eds.name).write_text(eds_edit(eds) if eds_edit else eds, encoding="utf-8")
    path = tmp_path / "device.toml"
    path.write_text(toml_edit(toml) if toml_edit else toml, encoding="utf-8")
    return path


def _move_corrections(eds: str) -> str:
    """The EDS with the corrections object at 0x2500 instead of 0x2300."""
    eds = re.sub(r"^\[2300(sub[0-9A-F]+)?\]", lambda m: f"[2500{m.group(1) or ''}]", eds, flags=re.M)
    return eds.replace("6=0x2300", "6=0x2500")


def test_a_profile_that_moves_the_corrections_is_honoured_over_a_real_uart_link(tmp_path: Path) -> None:
    from sinsbench.drivers.uart import UartLink
    from sinsbench.session.identity import WrongDeviceError, probe_layout
    from sinsbench.session.writeback import write_corrections
    from sinsbench.sim.block import VirtualBlock
    from sinsbench.sim.scenarios import load_scenario
    from sinsbench.sim.uart_server import UartBlockServer

    prof = load_profile(
        _copy(tmp_path, _move_corrections, lambda t: t.replace("corrections = 0x2300", "corrections = 0x2500"))
    )
    assert prof.objects.corrections == 0x2500 and prof.ranges.f_b_max == 0.05
    block = VirtualBlock(load_scenario("quiet").spec, 3, link="uart", profile=prof)
    block.write(*block.od.objects.stream_state, 0)
    with UartBlockServer.pty(block, speed=None) as server:
        link = UartLink(server.url, reply_timeout=TEST_REPLY_TIMEOUT_S, od=prof.od(uart=True))
        with link:
            probe_layout(link.read, False, link.od)  # the profile's layout: the block has it
            with pytest.raises(WrongDeviceError, match="0x2300"):
                probe_layout(link.read, False)  # the shipped layout: this block has no 0x2300
            with pytest.raises(ParameterError) as no_2300:
                link.read(0x2300, 1)
            assert no_2300.value.code == abort.NO_OBJECT
            want = Corrections([1e-3, -2e-3, 5e-4], [1e-6, 0.0, -3e-6])
            out = write_corrections(link, want, 1_800_000_000, link.read_corrections())
            assert out.ok, out.message
            _, stamp, apply = link.read_corrections()
    np.testing.assert_allclose(block.corrections().f_b, want.f_b, rtol=1e-6)
    np.testing.assert_allclose(block.corrections().g_b, want.g_b, rtol=1e-6)
    assert (block.read(0x2500, 7), block.read(0x2500, 8), stamp, apply) == (1_800_000_000, 1, 1_800_000_000, 1)


def test_a_tighter_eds_range_is_honoured_by_the_review_floors_and_the_checks(tmp_path: Path) -> None:
    def tighten(eds: str) -> str:  # f_b X, Y, Z: ±0.02 m/s² (≈ 2.04 mg) instead of ±0.05
        return re.sub(
            r"(\[2300sub[123]\][^\[]*?)LowLimit=-0\.05\nHighLimit=0\.05", r"\1LowLimit=-0.02\nHighLimit=0.02", eds
        )

    ok = load_profile(_copy(tmp_path, tighten))  # the shipped review (1 mg) fits
    assert ok.ranges.f_b_max == 0.02 and ok.ranges.g_b_max == 1e-4
    assert Corrections([0.03, 0, 0], [0, 0, 0]).range_violations(ok.ranges) == ["f_b[X] = 0.03 exceeds ±0.02"]
    assert Corrections([0.03, 0, 0], [0, 0, 0]).range_violations(SHIPPED.ranges) == []
    three_mg = lambda t: t.replace("f_limit_mg = 1.0", "f_limit_mg = 3.0")  # noqa: E731
    floor = r"device\.toml: key 'review\.f_limit_mg' = 3 mg is looser than its floor of 2\.0394\d* mg"
    with pytest.raises(ConfigError, match=floor):
        load_profile(_copy(tmp_path, tighten, three_mg))
    load_profile(_copy(tmp_path, None, three_mg))  # the shipped EDS: 3 mg fits its 5.1 mg


@pytest.mark.parametrize(
    ("toml_edit", "key", "eds_says"),
    [
        (lambda t: t.replace("dv_lsb_m_s = 1e-6", "dv_lsb_m_s = 2e-6"), "sampling.dv_lsb_m_s", "0x2000 sub 2"),
        (lambda t: t.replace("dth_lsb_rad = 1e-9", "dth_lsb_rad = 1e-8"), "sampling.dth_lsb_rad", "0x2000 sub 3"),
        (lambda t: t.replace("default_rate_hz = 200", "default_rate_hz = 400"), "default_rate_hz", "0x2000 sub 1"),
        (lambda t: t.replace("heartbeat_ms = 100", "heartbeat_ms = 50"), "canopen.heartbeat_ms", "0x1017"),
        (lambda t: t.replace("bitrate = 1000000", "bitrate = 500000"), "canopen.bitrate", "BaudRate_"),
        (lambda t: t.replace("record = 0x2400", "record = 0x2600"), "objects.record", "0x2600"),
        (lambda t: t.replace("sample = 0x2010", "sample = 0x2011"), "objects.sample", "subs up to 0"),
    ],
)
def test_a_profile_that_contradicts_its_eds_is_refused_naming_the_file_and_the_key(
    tmp_path: Path, toml_edit, key: str, eds_says: str
) -> None:
    path = _copy(tmp_path, None, toml_edit)
    assert path.read_text() != SHIPPED.path.read_text()
    with pytest.raises(ConfigError) as info:
        load_profile(path)
    msg = str(info.value)
    assert str(path) in msg and key in msg and eds_says in msg, msg


def test_an_eds_without_the_subs_the_code_uses_is_refused_naming_the_key(tmp_path: Path) -> None:
    def short(eds: str) -> str:  # the accelerometer object without sub 21 (M- ZY)
        return re.sub(r"\[2100sub15\][^\[]*", "", eds).replace("DefaultValue=0x15\n", "DefaultValue=0x14\n")

    with pytest.raises(ConfigError, match=r"key 'objects\.accelerometer' = 0x2100: the EDS .* subs up to 20"):
        load_profile(_copy(tmp_path, short))

    def no_limit(eds: str) -> str:
        return re.sub(r"(\[2200sub7\][^\[]*?)LowLimit=-0\.001\n", r"\1", eds)

    with pytest.raises(ConfigError, match=r"key 'eds': 0x2200 sub 7: .*no LowLimit/HighLimit"):
        load_profile(_copy(tmp_path, no_limit))


def test_the_virtual_block_sends_the_tpdos_its_eds_maps(tmp_path: Path) -> None:
    """An EDS that groups the sample fields otherwise: the virtual block packs its TPDOs by it
    and the CANopen link, reading the mapping from the block, gets the same samples as from the
    shipped grouping (real python-can virtual bus, the canopen stack)."""
    from sinsbench.drivers.canopen_link import CanopenLink
    from sinsbench.session.identity import check_mapping
    from sinsbench.sim.block import VirtualBlock
    from sinsbench.sim.can_server import CanBlockServer
    from sinsbench.sim.scenarios import load_scenario

    def regroup(eds: str) -> str:  # TPDO1: dth X, dv X; TPDO2: dv Y, dv Z (TPDO3, 4 as shipped)
        swap = {
            "[1A00sub1]": "0x20100420",
            "[1A00sub2]": "0x20100120",
            "[1A01sub1]": "0x20100220",
            "[1A01sub2]": "0x20100320",
        }
        for section, value in swap.items():
            eds = re.sub(rf"(\{section[:-1]}\][^\[]*?DefaultValue=)0x[0-9A-F]+", rf"\g<1>{value}", eds)
        return eds

    def tpdo1(prof: DeviceProfile) -> list[int]:  # what the EDS maps into TPDO1
        return [prof.od().entry(0x1A00, 1).default, prof.od().entry(0x1A00, 2).default]

    regrouped = load_profile(_copy(tmp_path, regroup))
    assert tpdo1(regrouped) == [0x20100420, 0x20100120] and tpdo1(SHIPPED) == [0x20100120, 0x20100220]
    spec = load_scenario("quiet").spec
    got = {}
    for name, prof in (("shipped", SHIPPED), ("regrouped", regrouped)):
        block = VirtualBlock(spec, 5, link="can", profile=prof)
        channel = f"facts-{os.getpid()}-{name}"
        with CanBlockServer(block, interface="virtual", channel=channel, speed=None):
            link = CanopenLink(interface="virtual", channel=channel, sdo_timeout=TEST_REPLY_TIMEOUT_S)
            with link:
                mapping = link.read_mapping()
                check_mapping(mapping, link.od)
                link.start_stream()
                b = collect(link, 400)
                link.stop_stream()
        assert mapping[0][1] == tpdo1(prof)  # the block reports its EDS's mapping
        assert link.stats.lost == 0
        got[name] = b[b.seq < 400]
    a, b = got["shipped"], got["regrouped"]
    assert len(a) == len(b) == 400
    assert np.array_equal(a.dv, b.dv) and np.array_equal(a.dth, b.dth) and np.array_equal(a.time_us, b.time_us)
    assert np.abs(a.dv.mean(0)).max() > 1000  # gravity's counts, not zeros: the fields are the real ones


def test_the_shipped_profile_reads_its_facts_from_its_eds() -> None:
    od = SHIPPED.od()
    o = SHIPPED.objects
    assert (SHIPPED.dv_lsb, SHIPPED.dth_lsb) == (od.default(*o.dv_lsb), od.default(*o.dth_lsb))
    assert SHIPPED.default_rate_hz == od.default(*o.rate) and SHIPPED.default_rate_hz in SHIPPED.rates_hz
    assert od.ranges.accel[6] == (-0.5, 0.5) and od.ranges.gyro[21] == (-1e-4, 1e-4)
    assert od.tpdo_count == 4 and od.bitrates == {SHIPPED.can_bitrate}
    assert not re.search(r"^description\s*=", SHIPPED.path.read_text(), re.M)  # parsed, never read: removed


def test_both_links_the_cli_builds_use_the_profiles_own_object_map(tmp_path: Path) -> None:
    """The composition root's drivers read the profile's ``[objects]``, not the shipped one: a
    profile that moves the corrections to 0x2500 gets a UART and a CANopen link that write there."""
    from sinsbench.commands.common import make_link
    from sinsbench.link import LinkAddress

    prof = load_profile(
        _copy(tmp_path, _move_corrections, lambda t: t.replace("corrections = 0x2300", "corrections = 0x2500"))
    )
    uart = make_link(LinkAddress("uart", port="/dev/null"), prof)
    can = make_link(LinkAddress("canopen", interface="virtual", channel="facts", node_id=0x21), prof)
    for link in (uart, can):
        assert link.od.objects == prof.objects and link.od.objects.corrections == 0x2500
        assert (0x2500, 1) in link.od and (0x2300, 1) not in link.od
    assert can.od.node_id == 0x21  # the address's node-ID, not the profile's
