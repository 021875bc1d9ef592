"""The one exception tree: every error sinsbench raises on purpose derives from :class:`SinsbenchError`.

The CLI turns an exception into its exit code by its type alone (never by an abort code or a
message): the code is the class attribute ``exit_code`` (one of the ``EXIT_*`` constants here),
inherited from the family unless a class sets its own, and ``lead`` the words put before the
message; :func:`sinsbench.commands.common.error_exit` reads them, and a test holds every class
below to the code drawn beside it. The tree (in brackets the module of a class that lives beside
the data or the code it belongs to, such as ``sinsbench.protocol.abort`` or ``drivers.lock``;
import it from there)::

    SinsbenchError                   base; never raised itself
    ├── UsageError                2  bad arguments: missing, conflicting, out of range (a ValueError)
    │   ├── BusBudgetError        2  the CAN bus cannot carry the block's stream [protocol.bus_budget]
    │   └── PoseError             2  a still pose the site cannot describe (gravity, reference axis) [core.pose_check]
    ├── FileError                 3  a file missing, unreadable, or one that must not be overwritten
    │   ├── ConfigError           3  a file a person wrote is malformed; names file and key (a ValueError)
    │   ├── RecordMissingError    3  no session-record folder at all (also a RecordError)
    │   ├── HistoryUnavailableError 3  the fleet history cannot be opened or written [history.store]
    │   └── SchemaTooNewError     3  the history's schema is from a newer sinsbench [history.schema]
    ├── LinkError                 4  the link cannot be opened, or has failed (port gone, bus off)
    │   ├── LinkUnavailableError  4  the link a command names cannot be opened
    │   │   └── PortBusyError     4  another process holds the port or the CAN node [drivers.lock]
    │   ├── NoReplyError          4  no reply in time: also a ParameterError, code 0x05040000 [protocol.abort]
    │   │   └── UnansweredError   4  after all tries; says whose lateness: block, line or host [drivers.base]
    │   ├── BadFrameError         4  the block answered with a frame that is no reply to the request
    │   ├── StreamStoppedError    4  the block stopped streaming samples
    │   └── TurntableError        4  the turntable refused a move or failed [turntable]
    ├── ParameterError            4  the block refused an access: ICD abort code, index, sub [protocol.abort]
    ├── RestartedError            4  the block restarted (power-on counter) since the data were taken
    ├── SessionAborted            6  the operator or the runner stopped the session; nothing was written
    │   ├── NothingWritten        6  a session's step stopped it before any write, and says so [session.stops]
    │   └── PoseNotReachedError   6  a pose of a plan was not reached: turned not as planned [estimators.dwells]
    ├── Motion                    6  the block moved; the session restarts the stage or aborts [session.outcomes]
    ├── CertainNoGo               5  the review can only say NO-GO: the countdown ends early [session.outcomes]
    ├── RecordError               7  a record cannot be replayed: truncated, tampered (a ValueError)
    │   └── RecordUnreadableError 7  a record folder the history cannot store [history.entry]
    ├── WrongDeviceError          8  the device is not the block the profile describes (8 is this alone)
    └── VerifyError               9  what was read back is not what was written (write-back unverified)

Outside the tree the CLI maps only Python's own (``commands.common.ERROR_EXITS``):
``FileNotFoundError`` and ``FileExistsError`` to 3, any other ``ValueError`` to 2, Ctrl-C to 130;
anything else is a bug and shows its traceback. Signals end a session with 128 + the signal's
number (129 SIGHUP, 130 SIGINT, 143 SIGTERM).
"""

from __future__ import annotations

from typing import ClassVar

__all__ = [
    "EXIT_ABORTED",
    "EXIT_BLOCK",
    "EXIT_CONFIG",
    "EXIT_INTERRUPTED",
    "EXIT_LINK",
    "EXIT_NOGO",
    "EXIT_OK",
    "EXIT_REPLAY",
    "EXIT_ROLLED_BACK",
    "EXIT_UNVERIFIED",
    "EXIT_USAGE",
    "BadFrameError",
    "ConfigError",
    "FileError",
    "LinkError",
    "LinkUnavailableError",
    "RecordError",
    "RecordMissingError",
    "RestartedError",
    "SessionAborted",
    "SinsbenchError",
    "StreamStoppedError",
    "UsageError",
    "VerifyError",
    "WrongDeviceError",
]


EXIT_OK = 0
"""Done (a session: corrections written and verified)."""
EXIT_USAGE = 2
"""Bad arguments or data."""
EXIT_CONFIG = 3
"""A missing, unreadable or malformed file (profile, site, scenario, record, history)."""
EXIT_LINK = 4
"""The link could not be opened or failed (a session: status link-error)."""
EXIT_NOGO = 5
"""A session's review said NO-GO: nothing was written."""
EXIT_ABORTED = 6
"""A session was aborted (Ctrl-C, no confirmation, a block never still): nothing was written."""
EXIT_REPLAY = 7
"""A replay was refused (truncated or tampered record) or did not reproduce the corrections."""
EXIT_BLOCK = 8
"""The device on the link is not the block the profile describes."""
EXIT_UNVERIFIED = 9
"""A write-back could not be verified and neither could its rollback: the block applies nothing
(0x2300 sub 8 = 0) or its state is unknown (session status unverified)."""
EXIT_ROLLED_BACK = 10
"""The block, on a healthy link, refused a write or read it back wrong, and the previous set was put
back and verified (session status rolled-back)."""
EXIT_INTERRUPTED = 130
"""Ctrl-C (SIGINT) outside a session: 128 + the signal's number, as a shell reports it."""


class SinsbenchError(Exception):
    """The base of every error sinsbench raises on purpose; its message is for the operator (it
    names the option, file, key or object concerned). Never raised itself: raise a family's class.

    Attributes:
        exit_code: the CLI's exit code for this type (None here: a family sets it).
        lead: the words the CLI puts before the message ("wrong device: ").
    """

    exit_code: ClassVar[int | None] = None
    lead: ClassVar[str] = ""


class UsageError(SinsbenchError, ValueError):
    """Bad arguments: an option missing, conflicting with another or out of its range (exit 2)."""

    exit_code = EXIT_USAGE


class FileError(SinsbenchError):
    """A file is missing, cannot be read, or must not be overwritten (exit 3)."""

    exit_code = EXIT_CONFIG


class ConfigError(FileError, ValueError):
    """A file a person wrote is malformed; the message names the file and the key (exit 3)."""


class LinkError(SinsbenchError):
    """The link cannot be opened, or has failed (port gone, bus off, node silent) (exit 4)."""

    exit_code = EXIT_LINK


class LinkUnavailableError(LinkError):
    """A link the command was asked to use cannot be opened (exit 4)."""


class BadFrameError(LinkError):
    """The block answered with a frame that is no reply to the request (a WRITE answered with a
    VALUE, say): the link does not carry the ICD's protocol as it should (exit 4)."""


class StreamStoppedError(LinkError):
    """The block stopped streaming: no sample for ``silent_s`` seconds (exit 4).

    Attributes:
        silent_s: how long no sample came, s.
    """

    def __init__(self, silent_s: float) -> None:
        self.silent_s = float(silent_s)
        super().__init__(f"the block stopped streaming (no sample for {self.silent_s:g} s)")


class RestartedError(SinsbenchError):
    """The block's power-on counter changed: it restarted since the session's data were taken (exit 4).

    Attributes:
        before, now: the power-on counts (0x2400 sub 4).
    """

    exit_code = EXIT_LINK

    def __init__(self, before: int, now: int) -> None:
        super().__init__(f"the block restarted (power-on count {before} → {now})")
        self.before, self.now = before, now


class SessionAborted(SinsbenchError):  # noqa: N818 - it is an outcome, not an error
    """The operator (Ctrl-C, a declined confirmation) or the runner stopped the session (exit 6)."""

    exit_code = EXIT_ABORTED


class RecordError(SinsbenchError, ValueError):
    """The record cannot be replayed (missing, truncated, tampered, inconsistent) (exit 7)."""

    exit_code = EXIT_REPLAY


class RecordMissingError(FileError, RecordError):
    """There is no record folder at all: a missing file (exit 3), not a refused record."""


class WrongDeviceError(SinsbenchError):
    """The device on the link is not the block the profile describes (the one cause of exit 8)."""

    exit_code = EXIT_BLOCK
    lead = "wrong device: "


class VerifyError(SinsbenchError):
    """What was read back is not what was written (exit 9: the write-back is unverified)."""

    exit_code = EXIT_UNVERIFIED
