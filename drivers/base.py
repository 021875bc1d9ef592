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

from sinsbench.core.coefficients import ACCEL_SUBS, CORRECTION_SUBS, GYRO_SUBS, CoefficientSet, Corrections
from sinsbench.link import BlockIdentity, BlockLink, LinkAddress, LinkError, LinkStats
from sinsbench.protocol import abort
from sinsbench.protocol.abort import NoReplyError, ParameterError
from sinsbench.protocol.od import (
    DEVICE_NAME,
    PRODUCT_CODE,
    RESTORE,
    RESTORE_SIGNATURE,
    REVISION_NUMBER,
    SERIAL_NUMBER,
    STORE,
    STORE_SIGNATURE,
    VENDOR_ID,
)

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

    _power_on: int | None = None  # the power-on counter last read (the record object's sub 4)

    def read(self, index: int, sub: int = 0) -> Any:
        """An OD entry's value (number or string)."""
        with self._request:
            ok, value = self._read_once(index, sub)
        if not ok:
            raise self._no_reply(index, sub, "reply")
        if (index, sub) == self.od.objects.power_on:
            self._power_on = int(value)
        return value

    def write(self, index: int, sub: int, value: Any) -> None:
        """Write an OD entry; returns once the block confirmed it."""
        self.write_raw(index, sub, self.od.entry(index, sub).encode(value))

    def write_raw(self, index: int, sub: int, data: bytes) -> None:
        """Write wire bytes as they are (no encoding: a wrong length reaches the block)."""
        entry = self.od.entry(index, sub)
        o = self.od.objects
        is_store = (index, sub) == STORE and data == entry.encode(STORE_SIGNATURE)
        with self._request:
            before = (self._read_once(*o.revision)[1], self._read_once(*o.power_on)[1]) if is_store else None
            for attempt in range(self.retries + 1):
                if attempt:
                    # The write may have landed and only its confirmation been lost: look first.
                    if is_store:
                        if self._store_landed(before):
                            return
                    elif "r" in entry.access and (index, sub) != RESTORE:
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
        ok, power = self._read_once(*self.od.objects.power_on)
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
        ok_r, revision = self._read_once(*self.od.objects.revision)
        ok_p, power = self._read_once(*self.od.objects.power_on)
        if before is None or not (ok_r and ok_p):
            raise NoReplyError(
                *STORE,
                "the store was not confirmed and the block does not "
                "answer: read the coefficient record back before trusting either set",
            )
        if power != before[1]:
            raise ParameterError(
                abort.GENERAL,
                *STORE,
                f"the block restarted during the store (revision "
                f"{revision}, was {before[0]}): what it held in RAM is gone; verify the stored set",
            )
        return revision != before[0]

    def store(self) -> None:
        """Store all parameters (0x1010 sub 1, "save"); pre-operational only."""
        self.write(*STORE, STORE_SIGNATURE)

    def restore(self) -> None:
        """Restore the lab coefficients (0x1011 sub 1, "load"); pre-operational only."""
        self.write(*RESTORE, RESTORE_SIGNATURE)

    def identity(self) -> BlockIdentity:
        """Read the block's identity, sampling and coefficient record."""
        r, o = self.read, self.od.objects
        return BlockIdentity(
            name=str(r(DEVICE_NAME, 0)),
            vendor_id=r(*VENDOR_ID),
            product_code=r(*PRODUCT_CODE),
            revision=r(*REVISION_NUMBER),
            serial=r(*SERIAL_NUMBER),
            rate_hz=r(*o.rate),
            dv_lsb=r(*o.dv_lsb),
            dth_lsb=r(*o.dth_lsb),
            coefficient_revision=r(*o.revision),
            coefficient_crc=r(*o.crc),
            lab_date=r(*o.lab_date),
            power_on_count=r(*o.power_on),
        )

    def read_coefficients(self) -> CoefficientSet:
        """The block's full coefficient set (accelerometer object subs 1–21, gyro object 1–30)."""
        o = self.od.objects
        accel = [self.read(o.accelerometer, s) for s in range(1, ACCEL_SUBS + 1)]
        gyro = [self.read(o.gyro, s) for s in range(1, GYRO_SUBS + 1)]
        return CoefficientSet.from_od(accel, gyro)

    def read_corrections(self) -> tuple[Corrections, int, int]:
        """The corrections object: the pre-launch corrections, the session stamp and the apply flag."""
        o = self.od.objects
        v = [self.read(o.corrections, s) for s in range(1, CORRECTION_SUBS + 1)]
        return (
            Corrections(np.asarray(v[0:3], float), np.asarray(v[3:6], float)),
            int(self.read(*o.stamp)),
            int(self.read(*o.apply)),
        )
