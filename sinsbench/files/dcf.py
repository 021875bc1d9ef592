"""The block's configuration as a DCF (CiA 306 device configuration file), written by canopen's
``export_od``: its EDS with each object the session read given its ``ParameterValue``, a
``[DeviceComissioning]`` section (node-ID, bit rate) and the block's name and serial in
``[Comments]``, so a CANopen tool (CANopen Magic, canopen's ``import_od``, a configuration manager)
can load, compare or download it.

A session writes ``as-found.dcf`` (what the block held when the session began) and
``as-left.dcf`` (what it held at the end) beside ``coefficients-before/after.toml``. Only what
was read gets a ``ParameterValue``: identity (0x1008, 0x1018), sampling (0x2000), the TPDO
layout (0x1800–0x1803 sub 1, 0x1A00–0x1A03), the coefficient set (0x2100, 0x2200), the
pre-launch corrections (0x2300) and, as found, the record (0x2400); an entry without one was not
read (a DCF consumer takes its ``DefaultValue``).
"""

from __future__ import annotations

import io
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from sinsbench.protocol.od import (
    COB_ID_SUB,
    DEVICE_NAME,
    PRODUCT_CODE,
    REVISION_NUMBER,
    SERIAL_NUMBER,
    TPDO_COMMUNICATION,
    TPDO_MAPPING,
    VENDOR_ID,
    ObjectMap,
)


def identity_values(ident: Mapping[str, Any], o: ObjectMap) -> dict[tuple[int, int], Any]:
    """Object values from a session's ``identity`` (``meta.json``): the device name, the identity
    object, the sampling object and the record object (``o``: the profile's ``[objects]``)."""
    v: dict[tuple[int, int], Any] = {}
    pairs = {
        (DEVICE_NAME, 0): "name",
        (VENDOR_ID[0], VENDOR_ID[1]): "vendor_id",
        (PRODUCT_CODE[0], PRODUCT_CODE[1]): "product_code",
        (REVISION_NUMBER[0], REVISION_NUMBER[1]): "revision",
        (SERIAL_NUMBER[0], SERIAL_NUMBER[1]): "serial",
        o.rate: "rate_hz",
        o.dv_lsb: "dv_lsb",
        o.dth_lsb: "dth_lsb",
        o.lab_date: "lab_date",
        o.revision: "coefficient_revision",
        o.crc: "coefficient_crc",
        o.power_on: "power_on_count",
    }
    for key, name in pairs.items():
        if ident.get(name) is not None:
            v[key] = ident[name]
    return v


def layout_values(layout: Iterable[Mapping[str, Any]], o: ObjectMap) -> dict[tuple[int, int], Any]:
    """The TPDO communication (sub 1) and mapping objects from a session's ``pdo_layout``
    (``meta.json``), the fields in the sample object ``o.sample``."""
    import struct

    v: dict[tuple[int, int], Any] = {}
    for n, p in enumerate(layout):
        v[(TPDO_COMMUNICATION + n, COB_ID_SUB)] = int(p["cob_id"])
        subs = [int(s) for s in p["subs"]]
        fmt = str(p["fmt"]).lstrip("<")
        v[(TPDO_MAPPING + n, 0)] = len(subs)
        for k, (sub, code) in enumerate(zip(subs, fmt, strict=True), start=1):
            v[(TPDO_MAPPING + n, k)] = o.sample << 16 | sub << 8 | struct.calcsize(code) * 8
    return v


def block_values(
    accel_od: Iterable[float],
    gyro_od: Iterable[float],
    f_b: Iterable[float],
    g_b: Iterable[float],
    stamp: int,
    apply: int,
    o: ObjectMap,
) -> dict[tuple[int, int], Any]:
    """The coefficient objects (the set in the OD's layout) and the corrections object, with its
    session stamp and apply flag (``o``: the profile's ``[objects]``)."""
    v: dict[tuple[int, int], Any] = {}
    for index, values in ((o.accelerometer, accel_od), (o.gyro, gyro_od)):
        for sub, x in enumerate(values, start=1):
            v[(index, sub)] = float(x)
    for sub, x in enumerate([*f_b, *g_b], start=1):
        v[(o.corrections, sub)] = float(x)
    v[o.stamp] = int(stamp)
    v[o.apply] = int(apply)
    return v


def dcf_text(
    eds: Path,
    values: Mapping[tuple[int, int], Any],
    node_id: int,
    bitrate: int | None,
    node_name: str,
    description: str,
) -> str:
    """The DCF: the EDS ``eds`` imported by canopen, each (index, sub) of ``values`` given as its
    value, written by ``canopen.export_od(..., doc_type="dcf")`` (``ParameterValue``, and
    ``[DeviceComissioning]`` with the node-ID and the bit rate); ``node_name`` and ``description``
    are its ``[Comments]``. A value for an object the EDS does not describe is a ValueError naming it."""
    import canopen
    from canopen.objectdictionary import ODVariable

    od: Any = canopen.import_od(str(eds), node_id)  # canopen is untyped here
    od.node_id = node_id  # import_od keeps it only from a [DeviceComissioning], which an EDS has not
    od.bitrate = bitrate or None
    for (index, sub), value in sorted(values.items()):
        obj = od.get(index)
        var = obj if isinstance(obj, ODVariable) and sub == 0 else None
        if obj is not None and not isinstance(obj, ODVariable) and sub in obj:
            var = obj[sub]
        if var is None:
            raise ValueError(f"{eds}: no object 0x{index:04X} sub {sub} to give a value to")
        var.value = value
    od.comments = "\n".join([description, node_name])
    out = io.StringIO()
    canopen.export_od(od, out, doc_type="dcf")
    return out.getvalue()
