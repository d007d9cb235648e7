"""Shared-memory segments named for the process that made them, so that a new process can find and
unlink what a crashed one left.

Each owner (one per :class:`~service.terrains.TerrainService`, so one per API
process) takes a tag ``dw<pid>_<6 hex>`` and holds an exclusive ``flock`` on
the file ``/dev/shm/<tag>.lock`` for its life; its segments are named
``<tag>_<8 hex>``.  The kernel drops a lock when its holder dies, by SIGKILL
too, so at start-up a tag whose lock can be taken (or whose lock file is gone)
belongs to a dead owner, and its segments are unlinked.  A lock, not the pid
alone: a pid is reused, and two containers sharing ``/dev/shm`` see different
pids for the same process, while a lock means the same to both.

The same goes for multiprocessing's named semaphores.  Under the spawn (or
forkserver) start method every lock of a ``multiprocessing`` queue, and so of
each planner process's executor, is a POSIX named semaphore, the file
``/dev/shm/sem.<name>``, kept until the lock is collected, because the child
opens it by name.  Within :meth:`SegmentOwner.naming_semaphores` they are named
``/<tag>_mp-<8 chars>`` (multiprocessing's prefix ``/mp`` made the owner's),
and the sweep unlinks a dead owner's.

Python's own resource tracker also unlinks a dead API's segments and
semaphores, once every process holding its pipe is gone; it cannot when it is
killed with them (an OOM kill of the group, ``docker kill`` of a container
whose /dev/shm is shared, systemd's SIGKILL of the unit): that is what the
sweep is for.  Linux only, like ``/dev/shm``; elsewhere segments and
semaphores keep Python's default names.
"""

from __future__ import annotations

import contextlib
import fcntl
import logging
import multiprocessing
import os
import re
import secrets
from collections.abc import Iterator
from multiprocessing import shared_memory

log = logging.getLogger("service.segments")

#: Where POSIX shared memory lives on Linux: a segment is a file there until it is unlinked.
SHM_DIR = "/dev/shm"

#: A segment of an owner: ``dw<pid>_<6 hex>_<8 hex>``; short enough for the 31 characters macOS allows.
_SEGMENT = re.compile(r"^(dw\d+_[0-9a-f]{6})_[0-9a-f]{8}$")
_LOCK = re.compile(r"^(dw\d+_[0-9a-f]{6})\.lock$")
#: A named semaphore of an owner: glibc keeps ``sem_open("/<tag>_mp-<8 chars>")`` as this file.
_SEMAPHORE = re.compile(r"^sem\.(dw\d+_[0-9a-f]{6})_mp-[0-9a-z_]+$")


class SegmentOwner:
    """Creates this process's shared-memory segments under a tag that outlives it only while it lives.

    Parameters
    ----------
    shm_dir : str
        The directory of POSIX shared memory (``/dev/shm``); when it does not
        exist, segments get Python's default names and nothing is swept.
    """

    def __init__(self, shm_dir: str = SHM_DIR) -> None:
        self._dir = shm_dir
        self.tag: str | None = None
        self._lock_fd: int | None = None
        if os.path.isdir(shm_dir):
            self._take_tag()

    def _take_tag(self) -> None:
        while True:
            tag = f"dw{os.getpid()}_{secrets.token_hex(3)}"
            path = os.path.join(self._dir, f"{tag}.lock")
            fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_EXCL, 0o600)
            fcntl.flock(fd, fcntl.LOCK_EX)
            # A sweep that took the lock between the create and the flock has unlinked the file:
            # then this lock is on no name, and a new tag is taken.
            try:
                same = os.stat(path).st_ino == os.fstat(fd).st_ino
            except FileNotFoundError:
                same = False
            if same:
                self.tag, self._lock_fd = tag, fd
                return
            os.close(fd)

    def create(self, size: int) -> shared_memory.SharedMemory:
        """A new segment of ``size`` bytes, named under this owner's tag."""
        if self.tag is None:
            return shared_memory.SharedMemory(create=True, size=size)
        while True:
            try:
                name = f"{self.tag}_{secrets.token_hex(4)}"
                return shared_memory.SharedMemory(name=name, create=True, size=size)
            except FileExistsError:  # one in 4 billion: draw again
                continue

    @contextlib.contextmanager
    def naming_semaphores(self) -> Iterator[None]:
        """Within the block, the named semaphores that multiprocessing makes in this process (the locks
        of its queues, an executor's among them) are named under this owner's tag, for a sweep to find.

        multiprocessing names them ``<prefix>-<8 random chars>`` with the prefix of the current
        process's configuration (``/mp``); the block sets it to ``/<tag>_mp`` and puts it back.
        Use it on the event loop's thread alone: the prefix is the process's, not the thread's.
        """
        config = getattr(multiprocessing.current_process(), "_config", None)
        if self.tag is None or not isinstance(config, dict) or "semprefix" not in config:
            yield
            return
        before = config["semprefix"]
        config["semprefix"] = f"/{self.tag}_mp"
        try:
            yield
        finally:
            config["semprefix"] = before

    def sweep(self) -> list[str]:
        """Unlink the segments and named semaphores of every dead owner, and their lock files; returns
        the names unlinked in /dev/shm (``sem.``-prefixed for a semaphore).

        An owner is dead when its lock can be taken, or when its lock file is
        gone (an owner makes the file before any segment and unlinks it last).
        """
        if self.tag is None:
            return []
        segments: dict[str, list[str]] = {}
        locks: set[str] = set()
        for name in os.listdir(self._dir):
            if m := _SEGMENT.match(name) or _SEMAPHORE.match(name):
                segments.setdefault(m.group(1), []).append(name)
            elif m := _LOCK.match(name):
                locks.add(m.group(1))
        swept: list[str] = []
        for tag in (segments.keys() | locks) - {self.tag}:
            lock_path = os.path.join(self._dir, f"{tag}.lock")
            try:
                fd = os.open(lock_path, os.O_RDWR)
            except FileNotFoundError:
                fd = None  # no lock file: its owner has ended
            try:
                if fd is not None:
                    try:
                        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                    except BlockingIOError:
                        continue  # alive
                for name in segments.get(tag, []):
                    try:
                        os.unlink(os.path.join(self._dir, name))
                        swept.append(name)
                    except FileNotFoundError:
                        pass
                if fd is not None:
                    try:
                        os.unlink(lock_path)  # while holding its lock, so no owner can be taking it anew
                    except FileNotFoundError:
                        pass
            finally:
                if fd is not None:
                    os.close(fd)
        if swept:
            log.warning(
                "unlinked %d shared-memory segments and named semaphores left by a process that died",
                len(swept),
            )
        return swept

    def close(self) -> None:
        """Give up the tag (after this owner's segments are released): unlink the lock file and unlock."""
        if self._lock_fd is None or self.tag is None:
            return
        try:
            os.unlink(os.path.join(self._dir, f"{self.tag}.lock"))
        except FileNotFoundError:
            pass
        os.close(self._lock_fd)
        self._lock_fd = None
