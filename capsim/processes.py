"""Worker processes that end with their parent, and pools that stop their workers on the way out.

A pool's workers would otherwise outlive a parent that is killed (SIGKILL, or SIGTERM, whose
default action ends the process without running any Python clean-up) and go on computing
forever. Two guards, both installed by `die_with_parent` in the worker's initializer:

- Linux: prctl(PR_SET_PDEATHSIG, SIGKILL) through ctypes, so the kernel kills the worker as soon
  as the parent goes (followed by a check that the parent did not go before the call).
- Everywhere: a daemon thread that polls os.getppid() every PARENT_POLL_S seconds and ends the
  worker (os._exit) once the parent has changed (the worker was re-parented to init or a
  subreaper): the fallback where prctl is unavailable.

A parent interrupted with SIGINT (KeyboardInterrupt) or ending on an error calls `stop_workers`,
which terminates the workers instead of waiting for their jobs to finish. It must be able to
notice the SIGINT at all: the kernel may deliver it to one of the pool's helper threads, and an
untimed wait of the main thread on a lock (`Future.result()`, `Executor.map`) is then never
interrupted, so the parent waits for its jobs forever. `ordered_results` waits in short slices instead.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import multiprocessing
import os
import signal
import sys
import threading
import time
from collections.abc import Iterable, Iterator
from concurrent.futures import Executor, Future

__all__ = ["PARENT_POLL_S", "RESULT_POLL_S", "die_with_parent", "ordered_results", "stop_workers"]

PARENT_POLL_S = 0.5
"""Seconds between the fallback's checks of the parent."""
RESULT_POLL_S = 0.2
"""Seconds of each slice of `ordered_results`' wait: how late a SIGINT can be noticed."""
_PR_SET_PDEATHSIG = 1


def die_with_parent() -> None:
    """Make this process end when its parent does (module docstring); call it in a pool's initializer.

    The parent is the process that started this one (`multiprocessing.parent_process`), not
    whatever os.getppid() says by the time the initializer runs: a parent killed before that
    would otherwise leave the worker watching init."""
    creator = multiprocessing.parent_process()
    parent = creator.pid if creator is not None and creator.pid is not None else os.getppid()
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
            libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
        except (OSError, AttributeError):
            pass  # the polling thread below still guards
    if os.getppid() != parent:  # the parent went before prctl took effect
        os._exit(1)

    def watch() -> None:
        while True:
            time.sleep(PARENT_POLL_S)
            if os.getppid() != parent:
                os._exit(1)

    threading.Thread(target=watch, name="capsim-parent-watch", daemon=True).start()


def stop_workers(executor: Executor) -> None:
    """Terminate a ProcessPoolExecutor's workers now and shut it down without waiting for jobs."""
    processes = dict(getattr(executor, "_processes", None) or {})
    for process in processes.values():
        if process.is_alive():
            process.terminate()
    executor.shutdown(wait=False, cancel_futures=True)
    for process in processes.values():
        process.join(timeout=5)
        if process.is_alive():
            process.kill()


def ordered_results(futures: Iterable[Future]) -> Iterator:
    """The results of `futures`, in their order, each waited for in slices of RESULT_POLL_S so
    that a SIGINT reaches the main thread (module docstring)."""
    for future in futures:
        while True:
            try:
                yield future.result(timeout=RESULT_POLL_S)
                break
            except TimeoutError:
                continue
