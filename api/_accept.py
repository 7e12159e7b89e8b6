"""Even spread of keep-alive connections over the processes of ``shapelib serve --workers N``.

The workers share one listening socket, and whichever wakes first accepts every connection
waiting in the queue: 16 clients connecting at once were split 11/5 between two workers in two
of three trials (``ss -tnp``), and the busier worker's clients then wait longer for every
request they make.  So the workers keep their open-connection counts on a small shared board
(a file the ``serve`` process creates and maps into each worker), and a worker that has just
accepted a connection while it holds at least two more than the least loaded live worker
pauses for a millisecond, up to ``PAUSE_STEPS`` times while the imbalance lasts, so that the
others accept the next connections in the queue (in the spirit of nginx's accept_mutex).  A
balanced server never pauses; the pause is paid per new connection, never per request.
"""

from __future__ import annotations

import contextlib
import mmap
import os
import struct
import time
from typing import Any

from uvicorn.protocols.http.httptools_impl import HttpToolsProtocol

#: Environment variable naming the board file (set by ``shapelib serve`` for its workers).
BOARD_ENV = "SHAPELIB_ACCEPT_BOARD"
#: Slots on the board: (pid, open connections) as two int64 each.
SLOTS = 64
_SLOT = struct.Struct("qq")
BOARD_BYTES = SLOTS * _SLOT.size
PAUSE_S = 0.001
PAUSE_STEPS = 5


def create_board(path: str) -> None:
    """Write an empty board at ``path`` (the ``serve`` process, before starting workers)."""
    with open(path, "wb") as fh:
        fh.write(b"\0" * BOARD_BYTES)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # pragma: no cover - someone else's process
        return True
    return True


class _Board:
    """This worker's view of the board: its own slot, and the others' counts."""

    def __init__(self, path: str) -> None:
        import fcntl

        self.fh = open(path, "r+b")  # noqa: SIM115 - kept open for the mapping's lifetime
        self.map = mmap.mmap(self.fh.fileno(), BOARD_BYTES)
        pid = os.getpid()
        fcntl.flock(self.fh, fcntl.LOCK_EX)
        try:
            self.slot = -1
            for i in range(SLOTS):
                other, _ = _SLOT.unpack_from(self.map, i * _SLOT.size)
                if other == 0 or other == pid or not _alive(other):
                    self.slot = i
                    _SLOT.pack_into(self.map, i * _SLOT.size, pid, 0)
                    break
        finally:
            fcntl.flock(self.fh, fcntl.LOCK_UN)

    def publish(self, count: int) -> None:
        if self.slot >= 0:
            _SLOT.pack_into(self.map, self.slot * _SLOT.size, os.getpid(), count)

    def least_other(self) -> int | None:
        """The smallest count among the other live workers (None when there are none)."""
        best: int | None = None
        for i in range(SLOTS):
            if i == self.slot:
                continue
            pid, count = _SLOT.unpack_from(self.map, i * _SLOT.size)
            if pid and _alive(pid):
                best = count if best is None else min(best, count)
        return best


_board: _Board | None = None
_board_failed = False


def _get_board() -> _Board | None:
    global _board, _board_failed
    if _board is None and not _board_failed:
        path = os.environ.get(BOARD_ENV)
        try:
            _board = _Board(path) if path else None
        except (OSError, ValueError, ImportError):
            _board = None
        _board_failed = _board is None
    return _board


class BalancedHttpToolsProtocol(HttpToolsProtocol):
    """uvicorn's httptools protocol, with the accept pause described in the module doc."""

    def connection_made(self, transport: Any) -> None:  # type: ignore[override]
        super().connection_made(transport)
        board = _get_board()
        if board is None:
            return
        board.publish(len(self.connections))
        for _ in range(PAUSE_STEPS):
            least = board.least_other()
            if least is None or len(self.connections) < least + 2:
                break
            time.sleep(PAUSE_S)

    def connection_lost(self, exc: Exception | None) -> None:
        super().connection_lost(exc)
        board = _get_board()
        if board is not None:
            with contextlib.suppress(ValueError):  # the mapping is gone at shutdown
                board.publish(len(self.connections))


# A worker takes its slot as soon as uvicorn loads this class in it (the ``serve`` process
# imports the module before it sets the variable), so that the first connections already see
# every worker on the board.
if os.environ.get(BOARD_ENV):
    _get_board()
