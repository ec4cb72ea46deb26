"""SIGINT and SIGTERM as a request to stop, for a main loop that polls it."""

from __future__ import annotations

import signal


class StopSignals:
    """Until restore(), SIGINT and SIGTERM only append their number to `received`.

    A flag, not an Event: setting an Event from a signal handler can deadlock with the
    thread waiting on it. The main loop polls it and stops what it runs in order.
    """

    def __init__(self) -> None:
        self.received: list[int] = []
        self.previous = {sig: signal.signal(sig, lambda signum, _: self.received.append(signum))
                         for sig in (signal.SIGINT, signal.SIGTERM)}

    def restore(self) -> None:
        for sig, handler in self.previous.items():
            signal.signal(sig, handler)
