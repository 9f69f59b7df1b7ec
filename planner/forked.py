"""Work done in a forked copy of this process: a plan's restarts beside its own search.

A fork shares everything a plan has built (the map's collision world, the compiled
kernels, the goal's heuristic and corridor) without copying or pickling it, which no
process pool can: the child runs one function, pickles its answer into a pipe and
leaves by ``os._exit``, running none of its parent's cleanup. POSIX only; where
``os.fork`` is missing (or fails) nothing is forked and the caller does the work
itself.
"""

from __future__ import annotations

import contextlib
import mmap
import os
import pickle
import select
import signal
import struct
import sys
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

__all__ = ["Forked", "Split"]

# How often a parent waiting on its child looks whether it should stop (s).
_POLL_S = 0.05


@dataclass(eq=False)
class Forked:
    """A forked child computing one value; :meth:`result` waits for it, :meth:`kill` ends it.

    >>> child = Forked.start(lambda: sum(range(10)))
    >>> child is None or child.result(lambda: False) == (True, 45)
    True
    """

    pid: int
    fd: int
    done: bool = False
    ok: bool = False
    value: Any = None

    @classmethod
    def start(cls, fn: Callable[[], Any]) -> Forked | None:
        """Fork a child that computes ``fn()``; ``None`` where no fork can be made."""
        if not hasattr(os, "fork"):
            return None
        r, w = os.pipe()
        try:
            with warnings.catch_warnings():
                # Python 3.12 warns of forking a process with threads (a worker's pipe
                # reader): the child takes no lock those threads hold, it only plans.
                warnings.simplefilter("ignore", DeprecationWarning)
                pid = os.fork()
        except OSError:
            os.close(r)
            os.close(w)
            return None
        if pid == 0:  # pragma: no cover - the child; its answer is what the tests check
            code = 1
            try:
                os.close(r)
                _die_with_parent()
                view = memoryview(pickle.dumps(fn(), protocol=pickle.HIGHEST_PROTOCOL))
                while view:
                    view = view[os.write(w, view) :]
                code = 0
            finally:
                os._exit(code)
        os.close(w)
        return cls(pid, r)

    def result(self, should_stop: Callable[[], bool]) -> tuple[bool, Any]:
        """``(True, value)`` once the child has answered; ``(False, None)`` if it failed or was stopped."""
        if self.done:
            return self.ok, self.value
        chunks: list[bytes] = []
        while True:
            if should_stop():
                self.kill()
                return False, None
            ready, _, _ = select.select([self.fd], [], [], _POLL_S)
            if not ready:
                continue
            chunk = os.read(self.fd, 1 << 20)
            if not chunk:
                break
            chunks.append(chunk)
        os.close(self.fd)
        _, status = os.waitpid(self.pid, 0)
        self.done = True
        if os.waitstatus_to_exitcode(status) == 0 and chunks:
            # Our own child's bytes, from our own pipe: nothing else could have written them.
            self.ok, self.value = True, pickle.loads(b"".join(chunks))
        return self.ok, self.value

    def kill(self) -> None:
        """End the child now (if it is still running) and reap it."""
        if self.done:
            return
        self.done = True
        with contextlib.suppress(ProcessLookupError):
            os.kill(self.pid, signal.SIGKILL)
        os.close(self.fd)
        with contextlib.suppress(ChildProcessError):
            os.waitpid(self.pid, 0)


def _die_with_parent() -> None:  # pragma: no cover - runs in the child
    """Have the kernel kill this child if its parent dies (Linux), so none outlives a killed worker."""
    parent = os.getppid()
    if sys.platform.startswith("linux"):
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    if os.getppid() != parent:  # the parent died before the request took hold
        os._exit(1)


@dataclass(eq=False)
class Split:
    """Items ``1..n`` shared out between a forked child, taking from the front, and its parent, from the back.

    Made before the fork, so both hold it; each item goes to whoever asks first, and
    the two meet somewhere in the middle, wherever their work has brought them. A
    one-byte pipe is the lock (fork-safe, nothing to clean up), an anonymous shared
    map holds the two ends.

    >>> s = Split.of(3)
    >>> s.front(), s.back(), s.front(), s.back()
    (1, 3, 2, None)
    >>> s.close()
    """

    _ends: mmap.mmap
    _r: int
    _w: int

    @classmethod
    def of(cls, n: int) -> Split:
        """Items ``1..n``, none taken."""
        ends = mmap.mmap(-1, 16)
        struct.pack_into("qq", ends, 0, 1, n)
        r, w = os.pipe()
        os.write(w, b"x")
        return cls(ends, r, w)

    def _take(self, from_front: bool) -> int | None:
        os.read(self._r, 1)  # the lock: one byte in the pipe
        try:
            front, back = struct.unpack_from("qq", self._ends, 0)
            if front > back:
                return None
            if from_front:
                struct.pack_into("q", self._ends, 0, front + 1)
                return int(front)
            struct.pack_into("q", self._ends, 8, back - 1)
            return int(back)
        finally:
            os.write(self._w, b"x")

    def front(self) -> int | None:
        """The next item from the front, ``None`` once none is left."""
        return self._take(True)

    def back(self) -> int | None:
        """The next item from the back, ``None`` once none is left."""
        return self._take(False)

    def close(self) -> None:
        """Release the pipe and the map (in the process that is done with them)."""
        os.close(self._r)
        os.close(self._w)
        self._ends.close()
