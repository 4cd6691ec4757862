"""Worker processes that end with their parent, in one place.

A pool worker whose parent is killed (even by SIGKILL, which runs no clean-up)
would otherwise be reparented to init and live on. :func:`exit_with_parent`,
run as a pool's initializer, asks the kernel on Linux for a SIGTERM at the
parent's death (``prctl(PR_SET_PDEATHSIG)``), and everywhere starts a watchdog
thread that checks every :data:`WATCHDOG_PERIOD` seconds that the parent is
still the process that started the worker. The multiprocessing resource
tracker then ends too, its last user gone.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import signal
import sys
import threading
import time

__all__ = ["WATCHDOG_PERIOD", "exit_with_parent"]

#: Seconds between a worker's checks that its parent is alive.
WATCHDOG_PERIOD = 1.0

_PR_SET_PDEATHSIG = 1


def exit_with_parent(parent: int) -> None:
    """Pool-worker initializer: end this process when ``parent`` (the pid that
    started it) dies (see the module docstring)."""
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
            libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0)
        except (OSError, AttributeError):  # pragma: no cover - an unusual libc
            pass
    if os.getppid() != parent:  # the parent died before the request above
        os._exit(1)

    def watch() -> None:
        while True:
            time.sleep(WATCHDOG_PERIOD)
            if os.getppid() != parent:
                os._exit(1)

    threading.Thread(target=watch, name="gaitopt-parent-watchdog", daemon=True).start()
