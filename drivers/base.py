"""What the drivers share: :class:`RetryingLink`, the parameter access of a
:class:`~sinsbench.link.BlockLink` (the one link interface, defined in :mod:`sinsbench.link` so the
session and the commands type against it without importing a driver) built on one try of a read
and one of a write. The interface's types are named here too, for the drivers.

Every refusal or silence from the block raises :class:`~sinsbench.protocol.abort.ParameterError`
with the ICD abort code and a plain message; a link that cannot be opened or has died raises
:class:`~sinsbench.link.LinkError`.
"""

from __future__ import annotations

import abc
from typing import Any

import numpy as np

from sinsbench.core.coefficients import ACCEL_SUBS, GYRO_SUBS, CoefficientSet, Corrections
from sinsbench.link import BlockIdentity, BlockLink, LinkAddress, LinkError, LinkStats
from sinsbench.protocol import abort
from sinsbench.protocol.abort import NoReplyError, ParameterError
from sinsbench.protocol.od import RESTORE_SIGNATURE, STORE_SIGNATURE

__all__ = ["BlockIdentity", "BlockLink", "LinkAddress", "LinkError", "LinkStats", "ParameterError", "RetryingLink"]


class RetryingLink(BlockLink):
    """A :class:`~sinsbench.link.BlockLink` whose parameter access is common to the drivers: a
    driver supplies one try of a read (:meth:`_send_read`) and of a write (:meth:`_send_write`);
    this class retries lost replies, and never applies a write twice in effect: before a write is
    sent again its value is read back, and a store is sent again only when the coefficient
    revision and the power-on counter show it neither happened nor was cut short by a restart.
    Once the power-on counter has been read, any write is sent again only while it still reads
    the same (never onto a new power-up).
    """

    # --- one try, per link ------------------------------------------------------------------
    @abc.abstractmethod
    def _send_read(self, index: int, sub: int) -> tuple[bool, bytes]:
        """One read request: (True, value bytes), (False, b"") when no reply came in time;
        ParameterError when the block refused."""

    @abc.abstractmethod
    def _send_write(self, index: int, sub: int, data: bytes) -> bool:
        """One write request: True when confirmed, False when no reply came in time;
        ParameterError when the block refused."""

    # --- parameters ------------------------------------------------------------------------
    def _read_once(self, index: int, sub: int) -> tuple[bool, Any]:
        entry = self.od.entry(index, sub)
        for attempt in range(self.retries + 1):
            if attempt:
                self.stats.retries += 1
            ok, data = self._send_read(index, sub)
            if ok:
                return True, entry.decode(data[: entry.size] if entry.size is not None else data)
        return False, None

    def _no_reply(self, index: int, sub: int, what: str) -> NoReplyError:
        return NoReplyError(
            index,
            sub,
            f"no {what} within {self.reply_window_s * 1e3:.0f} ms after {self.retries + 1} tries",
        )

    _power_on: int | None = None  # the power-on counter last read (0x2400 sub 4)

    def read(self, index: int, sub: int = 0) -> Any:
        """An OD entry's value (number or string)."""
        with self._request:
            ok, value = self._read_once(index, sub)
        if not ok:
            raise self._no_reply(index, sub, "reply")
        if (index, sub) == (0x2400, 4):
            self._power_on = int(value)
        return value

    def write(self, index: int, sub: int, value: Any) -> None:
        """Write an OD entry; returns once the block confirmed it."""
        self.write_raw(index, sub, self.od.entry(index, sub).encode(value))

    def write_raw(self, index: int, sub: int, data: bytes) -> None:
        """Write wire bytes as they are (no encoding: a wrong length reaches the block)."""
        entry = self.od.entry(index, sub)
        is_store = (index, sub) == (0x1010, 1) and data == entry.encode(STORE_SIGNATURE)
        with self._request:
            before = (self._read_once(0x2400, 2)[1], self._read_once(0x2400, 4)[1]) if is_store else None
            for attempt in range(self.retries + 1):
                if attempt:
                    # The write may have landed and only its confirmation been lost: look first.
                    if is_store:
                        if self._store_landed(before):
                            return
                    elif "r" in entry.access and (index, sub) != (0x1011, 1):
                        ok, now = self._read_once(index, sub)
                        if ok and entry.encode(now) == data:
                            return
                    if self._power_on is not None and not self._same_power_up(index, sub):
                        continue  # the block does not answer: a resend could land on a new power-up
                    self.stats.retries += 1
                if self._send_write(index, sub, data):
                    return
        raise self._no_reply(index, sub, "confirmation")

    def _same_power_up(self, index: int, sub: int) -> bool:
        """Before a resend: True when the power-on counter still reads as last read, False when it
        cannot be read; raises when the block restarted (a write from before is not sent again)."""
        ok, power = self._read_once(0x2400, 4)
        if ok and int(power) != self._power_on:
            raise ParameterError(
                abort.GENERAL,
                index,
                sub,
                f"the block restarted (power-on count {self._power_on} → {power}) before the write was "
                "confirmed: it is not sent again",
            )
        return bool(ok)

    def _store_landed(self, before: tuple[Any, Any] | None) -> bool:
        """After an unconfirmed store: True when it landed, False when it provably did not (send
        it again); raises when that cannot be known or the block restarted meanwhile."""
        ok_r, revision = self._read_once(0x2400, 2)
        ok_p, power = self._read_once(0x2400, 4)
        if before is None or not (ok_r and ok_p):
            raise NoReplyError(
                0x1010,
                1,
                "the store was not confirmed and the block does not "
                "answer: read the coefficient record back before trusting either set",
            )
        if power != before[1]:
            raise ParameterError(
                abort.GENERAL,
                0x1010,
                1,
                f"the block restarted during the store (revision "
                f"{revision}, was {before[0]}): what it held in RAM is gone; verify the stored set",
            )
        return revision != before[0]

    def store(self) -> None:
        """Store all parameters (0x1010 sub 1, "save"); pre-operational only."""
        self.write(0x1010, 1, STORE_SIGNATURE)

    def restore(self) -> None:
        """Restore the lab coefficients (0x1011 sub 1, "load"); pre-operational only."""
        self.write(0x1011, 1, RESTORE_SIGNATURE)

    def identity(self) -> BlockIdentity:
        """Read the block's identity, sampling and coefficient record."""
        r = self.read
        return BlockIdentity(
            name=str(r(0x1008, 0)),
            vendor_id=r(0x1018, 1),
            product_code=r(0x1018, 2),
            revision=r(0x1018, 3),
            serial=r(0x1018, 4),
            rate_hz=r(0x2000, 1),
            dv_lsb=r(0x2000, 2),
            dth_lsb=r(0x2000, 3),
            coefficient_revision=r(0x2400, 2),
            coefficient_crc=r(0x2400, 3),
            lab_date=r(0x2400, 1),
            power_on_count=r(0x2400, 4),
        )

    def read_coefficients(self) -> CoefficientSet:
        """The block's full coefficient set (0x2100 subs 1–21, 0x2200 subs 1–30)."""
        accel = [self.read(0x2100, s) for s in range(1, ACCEL_SUBS + 1)]
        gyro = [self.read(0x2200, s) for s in range(1, GYRO_SUBS + 1)]
        return CoefficientSet.from_od(accel, gyro)

    def read_corrections(self) -> tuple[Corrections, int, int]:
        """0x2300: the pre-launch corrections, the session stamp and the apply flag."""
        v = [self.read(0x2300, s) for s in range(1, 9)]
        return Corrections(np.asarray(v[0:3], float), np.asarray(v[3:6], float)), int(v[6]), int(v[7])
