"""What the drivers share: :class:`RetryingLink`, the parameter access of a
:class:`~sinsbench.link.BlockLink` (the one link interface, defined in :mod:`sinsbench.link` so the
session and the commands type against it without importing a driver) built on one try of a read
and one of a write. The interface's types are named here too, for the drivers.

Every refusal or silence from the block raises :class:`~sinsbench.protocol.abort.ParameterError`
with the ICD abort code and a plain message (silence: :class:`UnansweredError`, which says whose
lateness it was); a link that cannot be opened or has died raises :class:`~sinsbench.link.LinkError`.
A try that got no reply is judged by the driver (:class:`Miss`): the block was silent, the line
lost frames meanwhile, or the host's own reader did not look at the line in time; only the
block's silence uses up the link's retries (docs/icd.md, "How sinsbench uses it").
"""

from __future__ import annotations

import abc
import enum
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np

from sinsbench.core.coefficients import ACCEL_SUBS, CORRECTION_SUBS, GYRO_SUBS, CoefficientSet, Corrections
from sinsbench.link import BlockIdentity, BlockLink, LinkAddress, LinkError, LinkStats
from sinsbench.protocol import abort
from sinsbench.protocol import od as cia301
from sinsbench.protocol.abort import NoReplyError, ParameterError
from sinsbench.protocol.od import ObjectDictionary

__all__ = [
    "HOST_GRACE_S",
    "BlockIdentity",
    "BlockLink",
    "LinkAddress",
    "LinkError",
    "LinkStats",
    "Miss",
    "ParameterError",
    "RetryingLink",
    "TryStats",
    "UnansweredError",
    "reply_wait",
]

NOISY_TRIES = 4
"""A request is tried at most this many times ``retries + 1`` in all, when tries are lost to the
line's noise or to the host's own lateness (which do not use up the retries)."""

HOST_GRACE_S = 1.0
"""How long past a reply window a request waits for its own reader to look at the line before the
try is given up as the host's lateness (not the block's): a host whose reader thread gets no CPU
for longer than this cannot run a session."""


class Miss(enum.Enum):
    """Why one try of a request got no reply."""

    SILENT = "silent"
    """The host read the line after the reply window and the reply was not there: the block."""
    NOISE = "noise"
    """The line dropped frames during the window (bad CRC, cut, junk): the reply or the request
    may have been one of them."""
    HOST_LATE = "host-late"
    """The host's reader did not read the line between the end of the window and the end of the
    host's grace: whether the block answered in time is not known."""


def reply_wait(now: float, deadline: float, heard: float, reading: bool, grace_s: float) -> float | Miss:
    """What a try whose reply window ends at ``deadline`` does at ``now`` (both monotonic, s) while
    its reply has not come: wait on, this many seconds (a float: to the window's end, or past it
    to the end of the host's grace ``grace_s`` while the host's reader has not looked at the link
    since the window ended: ``heard`` is when it last looked, every reply received by then handed
    on), or give up: :attr:`Miss.SILENT` once the reader looked after the window without the reply,
    or is not reading at all (the block's silence), :attr:`Miss.HOST_LATE` once the grace ran out
    first (the host was late). The one rule of both links' waits."""
    if now < deadline:
        return deadline - now
    if heard >= deadline or not reading:
        return Miss.SILENT
    if now >= deadline + grace_s:
        return Miss.HOST_LATE
    return deadline + grace_s - now


@dataclass
class TryStats:
    """How the tries of a link's requests went, beyond :class:`~sinsbench.link.LinkStats`.

    Attributes:
        misses: tries without a reply, by :class:`Miss`.
        host_late_replies: replies the host's reader took only after their window, from bytes it
            had not looked for before the window ended (taken: the block may well have been on time).
        host_late_max_s: the longest the reader was behind the end of a window, s.
    """

    misses: dict[Miss, int]
    host_late_replies: int = 0
    host_late_max_s: float = 0.0

    @classmethod
    def new(cls) -> TryStats:
        return cls(dict.fromkeys(Miss, 0))


class UnansweredError(NoReplyError):
    """A request got no reply after all its tries (exit 4, like every :class:`NoReplyError`).

    Attributes:
        late: whose lateness ended it: ``"block"`` (the host read the line after every counted
            window and no reply was there), ``"line"`` (tries lost to noise ran out) or ``"host"``
            (tries ran out while the host's own reader was late).
        misses: the request's tries without a reply, by :class:`Miss`.
    """

    def __init__(
        self,
        index: int,
        sub: int,
        message: str | None = None,
        late: str = "block",
        misses: dict[Miss, int] | None = None,
    ) -> None:
        super().__init__(index, sub, message)
        self.late = late
        self.misses = dict(misses or dict.fromkeys(Miss, 0))


class _Tries:
    """The tries of one request: it goes on while the block's silences (:data:`Miss.SILENT`) are
    fewer than ``retries + 1`` and all tries fewer than :data:`NOISY_TRIES` times that."""

    def __init__(self, retries: int) -> None:
        self.counted = retries + 1
        self.misses = dict.fromkeys(Miss, 0)

    def __iter__(self) -> Iterator[int]:
        attempt = 0
        while self.misses[Miss.SILENT] < self.counted and attempt < NOISY_TRIES * self.counted:
            yield attempt
            attempt += 1

    def miss(self, why: Miss) -> None:
        self.misses[why] += 1

    @property
    def late(self) -> str:
        """Whose lateness ran the tries out."""
        if self.misses[Miss.SILENT] >= self.counted:
            return "block"
        return "host" if self.misses[Miss.HOST_LATE] >= self.misses[Miss.NOISE] else "line"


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

    def __init__(self, od: ObjectDictionary, retries: int, reply_window_s: float) -> None:
        super().__init__(od, retries, reply_window_s)
        self.tries = TryStats.new()
        self._miss = Miss.SILENT  # why the driver's last try got no reply (a driver that cannot tell: silent)
        self._unanswered: _Tries | None = None  # the tries of the last read that got no reply

    def _try_read(self, index: int, sub: int, tries: _Tries) -> tuple[bool, bytes]:
        self._miss = Miss.SILENT
        ok, data = self._send_read(index, sub)
        if not ok:
            tries.miss(self._miss)
            self.tries.misses[self._miss] += 1
        return ok, data

    def _try_write(self, index: int, sub: int, data: bytes, tries: _Tries) -> bool:
        self._miss = Miss.SILENT
        ok = self._send_write(index, sub, data)
        if not ok:
            tries.miss(self._miss)
            self.tries.misses[self._miss] += 1
        return ok

    # --- parameters ------------------------------------------------------------------------
    def _read_once(self, index: int, sub: int) -> tuple[bool, Any]:
        entry = self.od.entry(index, sub)
        tries = _Tries(self.retries)
        for attempt in tries:
            if attempt:
                self.stats.retries += 1
            ok, data = self._try_read(index, sub, tries)
            if ok:
                return True, entry.decode(data[: entry.size] if entry.size is not None else data)
        self._unanswered = tries
        return False, None

    def _no_reply(self, index: int, sub: int, what: str, tries: _Tries | None) -> NoReplyError:
        m = tries.misses if tries is not None else dict.fromkeys(Miss, 0)
        n = sum(m.values())
        text = f"no {what} within {self.reply_window_s * 1e3:.0f} ms after {n} tries"
        why = []
        if m[Miss.SILENT]:
            why.append(f"{m[Miss.SILENT]} with the host reading the line after the window (the block was late)")
        if m[Miss.NOISE]:
            why.append(f"{m[Miss.NOISE]} lost to line noise (frames dropped on the line meanwhile)")
        if m[Miss.HOST_LATE]:
            why.append(
                f"{m[Miss.HOST_LATE]} with the host's own reader late (behind by up to "
                f"{self.tries.host_late_max_s * 1e3:.0f} ms: the host is overloaded, the block may have answered)"
            )
        late = tries.late if tries is not None else "block"
        return UnansweredError(index, sub, f"{text}: {'; '.join(why)}" if why else text, late, m)

    _power_on: int | None = None  # the power-on counter last read (the record object's sub 4)

    def read(self, index: int, sub: int = 0) -> Any:
        """An OD entry's value (number or string)."""
        with self._request:
            ok, value = self._read_once(index, sub)
        if not ok:
            raise self._no_reply(index, sub, "reply", self._unanswered)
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
        is_store = (index, sub) == cia301.STORE and data == entry.encode(cia301.STORE_SIGNATURE)
        with self._request:
            before = (self._read_once(*o.revision)[1], self._read_once(*o.power_on)[1]) if is_store else None
            tries = _Tries(self.retries)
            for attempt in tries:
                if attempt:
                    # The write may have landed and only its confirmation been lost: look first.
                    if is_store:
                        if self._store_landed(before):
                            return
                    elif "r" in entry.access and (index, sub) != cia301.RESTORE:
                        ok, now = self._read_once(index, sub)
                        if ok and entry.encode(now) == data:
                            return
                    if self._power_on is not None and not self._same_power_up(index, sub):
                        tries.miss(Miss.SILENT)  # no answer: a resend could land on a new power-up
                        continue
                    self.stats.retries += 1
                if self._try_write(index, sub, data, tries):
                    return
        raise self._no_reply(index, sub, "confirmation", tries)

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
                *cia301.STORE,
                "the store was not confirmed and the block does not "
                "answer: read the coefficient record back before trusting either set",
            )
        if power != before[1]:
            raise ParameterError(
                abort.GENERAL,
                *cia301.STORE,
                f"the block restarted during the store (revision "
                f"{revision}, was {before[0]}): what it held in RAM is gone; verify the stored set",
            )
        return revision != before[0]

    def store(self) -> None:
        """Store all parameters (0x1010 sub 1, "save"); pre-operational only."""
        self.write(*cia301.STORE, cia301.STORE_SIGNATURE)

    def restore(self) -> None:
        """Restore the lab coefficients (0x1011 sub 1, "load"); pre-operational only."""
        self.write(*cia301.RESTORE, cia301.RESTORE_SIGNATURE)

    def identity(self) -> BlockIdentity:
        """Read the block's identity, sampling and coefficient record."""
        r, o = self.read, self.od.objects
        return BlockIdentity(
            name=str(r(cia301.DEVICE_NAME, 0)),
            vendor_id=r(*cia301.VENDOR_ID),
            product_code=r(*cia301.PRODUCT_CODE),
            revision=r(*cia301.REVISION_NUMBER),
            serial=r(*cia301.SERIAL_NUMBER),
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
