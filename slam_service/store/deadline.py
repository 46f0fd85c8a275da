"""A bound on every database call, for the one wait that no server-side timeout ends.

``statement_timeout`` is enforced by the server's own process, and TCP gives up
on data the peer never acknowledges (``tcp_user_timeout``). Neither ends a wait
on a peer whose kernel still acknowledges but which never answers: a server
process stopped (SIGSTOP, a paused VM) or a proxy that stopped forwarding. So a
watchdog thread shuts down the socket of a call that overran its deadline; the
driver then fails the call as a lost connection.
"""

from __future__ import annotations

import itertools
import os
import socket
import threading
import time


class Deadlines:
    """Calls in flight, each with its connection's socket and its deadline; one thread ends the late ones."""

    def __init__(self, limit: float, poll: float = 0.25) -> None:
        self.limit = limit
        self._poll = min(poll, limit / 4)
        self._calls: dict[int, tuple[float, int]] = {}  # call -> (deadline, socket descriptor)
        self._ids = itertools.count()
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._watch, name="slam-store-deadlines", daemon=True)
        self._thread.start()

    def start(self, fd: int) -> int:
        """Watch the call about to use socket ``fd``; the token to :meth:`end` it with."""
        token = next(self._ids)
        with self._lock:
            self._calls[token] = (time.monotonic() + self.limit, fd)
        return token

    def end(self, token: int) -> None:
        """The call is over: before its connection goes back to the pool, so no other call's socket is shut."""
        with self._lock:
            self._calls.pop(token, None)

    def in_flight(self) -> int:
        """How many calls hold a connection now."""
        with self._lock:
            return len(self._calls)

    def _watch(self) -> None:
        while not self._stop.wait(self._poll):
            now = time.monotonic()
            with self._lock:
                late = [token for token, (deadline, _) in self._calls.items() if deadline <= now]
                for token in late:
                    _, fd = self._calls.pop(token)
                    _shut_down(fd)

    def close(self) -> None:
        self._stop.set()
        self._thread.join()


def _shut_down(fd: int) -> None:
    """Shut the socket down for both directions; the driver keeps its descriptor, and sees end of file."""
    try:
        with socket.socket(fileno=os.dup(fd)) as duplicate:
            duplicate.shutdown(socket.SHUT_RDWR)
    except OSError:
        pass  # closed meanwhile: the call is failing already
