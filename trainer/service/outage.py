"""The label store out of reach for a while (PostgreSQL crashed or restarting, the network down, a
SQLite lock held past its busy timeout): what a worker and a run's trainer do about it.

They wait and try again (`retrying`: after 0.5 s, doubling up to 5 s between tries, for as long as
it takes), say so once per outage on the log (one line when it starts, one when the store is back,
whichever thread of the process saw it first) and never exit for it. Any other error goes on as
before. The engine pings a pooled connection before handing it out (`storage.db`), so the first
try after the database is back gets a fresh connection."""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from typing import Optional, TypeVar

from storage.faults import UNREACHABLE, store_fault

log = logging.getLogger(__name__)

FIRST_S = 0.5
"""Seconds before the first try again."""
MAX_S = 5.0
"""The longest wait between two tries."""

T = TypeVar("T")


def unreachable(exc: BaseException) -> bool:
    """Whether `exc` (or what it wraps or was raised from) says the store cannot be reached now
    (`storage.faults`): connection refused or lost, the server shutting down or in recovery, no
    pool connection in time, a SQLite lock not freed within the busy timeout. A full disk is not
    an outage."""
    return store_fault(exc) == UNREACHABLE


class _State:
    """Whether this process is in an outage, so that its threads log it once between them."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.since: Optional[float] = None

    def down(self, what: str, exc: BaseException) -> None:
        with self.lock:
            if self.since is not None:
                return
            self.since = time.monotonic()
        reason = str(getattr(exc, "orig", None) or exc).strip().splitlines()
        log.warning("the label store is unreachable (%s: %s); %s waits, trying again every %.1f-%.0f s",
                    type(exc).__name__, reason[0] if reason else "", what, FIRST_S, MAX_S)

    def up(self) -> None:
        with self.lock:
            if self.since is None:
                return
            since, self.since = self.since, None
        log.warning("the label store is back after %.1f s", time.monotonic() - since)


STATE = _State()


def retrying(fn: Callable[[], T], what: str, *, stop: Optional[threading.Event] = None) -> T:
    """`fn()`, tried again while the store is unreachable (`unreachable`), with a bounded backoff;
    other errors are raised. `stop`: set, a wait ends early and the last error is raised."""
    delay = FIRST_S
    while True:
        try:
            out = fn()
        except Exception as e:
            if not unreachable(e):
                raise
            STATE.down(what, e)
            if stop is not None:
                if stop.wait(delay):
                    raise
            else:
                time.sleep(delay)
            delay = min(2 * delay, MAX_S)
            continue
        STATE.up()
        return out


def note(fn: Callable[[], object], what: str) -> bool:
    """`fn()` once, for work that is tried again anyway (a heartbeat, a recovery pass): an outage
    of the store is logged (once) and passed over; returns whether `fn` ran."""
    try:
        fn()
    except Exception as e:
        if not unreachable(e):
            raise
        STATE.down(what, e)
        return False
    STATE.up()
    return True
