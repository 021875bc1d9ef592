"""An independent SINS-R1 block, written from the SINS-R1 ICD (docs/icd.md restates it) and the
error model (docs/method.md §2) alone
(not from sinsbench's own virtual block), to test sinsbench as a user would against a block
written by someone else from the same contract.

* :mod:`.physics`: a still block's raw increments (gravity, Earth rate, drift, noise, carry).
* :mod:`.block`: the object dictionary and state (write checks, store/restore, banks, CRC-32).
* :mod:`.uart_block`: served on a pseudo-terminal (ICD §3).
* :mod:`.canopen_block`: a minimal CiA 301 slave on raw python-can (ICD §4).

:class:`BlockSpec` gathers the knobs; :func:`make_block` builds the block for one link.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .block import IndependentBlock
from .physics import C_bn_from_euler, StillBlockPhysics

__all__ = ["SHIPPED_PRODUCT", "SHIPPED_VENDOR", "BlockSpec", "IndependentBlock", "make_block"]

SHIPPED_VENDOR = 0x53494E53  # what the shipped SINS-R1 profile pins (not fixed by the ICD)
SHIPPED_PRODUCT = 0x00005231

DEG = np.pi / 180.0
DEG_PER_H = DEG / 3600.0  # rad/s per °/h
MG = 9.80665e-3  # m/s² per mg


@dataclass
class BlockSpec:
    """What the block is and where it stands.

    Attitude: roll, pitch, yaw in degrees (NED 3-2-1; yaw = heading of body X from true north).
    Drift (what the lab-compensated output reads in excess of the truth; the session should
    find ``-drift``): ``drift_f_b`` m/s², ``drift_g_b`` rad/s. Noise: ``vrw`` m/s/√s, ``arw`` rad/√s.
    """

    lat_deg: float = 35.7
    height_m: float = 120.0
    roll_deg: float = 0.0
    pitch_deg: float = 0.0
    yaw_deg: float = 30.0
    drift_f_b: np.ndarray = field(default_factory=lambda: np.array([0.15, -0.10, 0.20]) * MG)
    drift_g_b: np.ndarray = field(default_factory=lambda: np.array([0.8, -1.2, 0.6]) * DEG_PER_H)
    b_lab: np.ndarray = field(default_factory=lambda: np.array([2.0e-3, -1.5e-3, 3.0e-3]))
    bg_lab: np.ndarray = field(default_factory=lambda: np.array([1.0e-6, -2.0e-6, 0.5e-6]))
    vrw: float = 3.0e-5
    arw: float = 1.5e-6
    seed: int = 7
    vendor_id: int = 0x000004D2
    product_code: int = 0x00000101
    serial: int = 4242

    @property
    def C_bn(self) -> np.ndarray:
        """DCM body -> ENU."""
        return C_bn_from_euler(self.roll_deg * DEG, self.pitch_deg * DEG, self.yaw_deg * DEG)

    @property
    def up_b(self) -> np.ndarray:
        """The local up direction in body axes."""
        return self.C_bn.T @ np.array([0.0, 0.0, 1.0])

    @property
    def azimuth_deg(self) -> float:
        """Azimuth of body X's horizontal projection, degrees clockwise from true north."""
        x_n = self.C_bn @ np.array([1.0, 0.0, 0.0])
        return float(np.degrees(np.arctan2(x_n[0], x_n[1])) % 360.0)

    def site_args(self) -> list[str]:
        """``sinsbench countdown`` site options for this block (its azimuth is body X's)."""
        return [
            "--lat", str(self.lat_deg), "--alt", str(self.height_m), "--azimuth", f"{self.azimuth_deg:.9f}",
            "--azimuth-axis", "+X",
        ]  # fmt: skip


def make_block(spec: BlockSpec, link: str, **knobs: object) -> IndependentBlock:
    """The block of ``spec`` for ``link`` (``"uart"`` or ``"can"``); ``knobs`` go to
    :class:`IndependentBlock` (earlier_set, lie_on_sub, power_cut_after_writes, ...)."""
    physics = StillBlockPhysics(
        spec.C_bn,
        spec.lat_deg * DEG,
        spec.height_m,
        spec.drift_f_b,
        spec.drift_g_b,
        spec.b_lab,
        spec.bg_lab,
        spec.vrw,
        spec.arw,
        np.random.default_rng(spec.seed),
    )
    return IndependentBlock(
        physics,
        link,
        vendor_id=spec.vendor_id,
        product_code=spec.product_code,
        serial=spec.serial,
        b_lab=spec.b_lab,
        bg_lab=spec.bg_lab,
        **knobs,  # type: ignore[arg-type]
    )
