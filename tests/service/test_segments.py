"""Shared-memory segments named for their owner: a dead owner's are swept, a live owner's never."""

from __future__ import annotations

import multiprocessing
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from service.segments import SHM_DIR, SegmentOwner
from tests.service.test_faults import descendants

pytestmark = pytest.mark.skipif(not os.path.isdir(SHM_DIR), reason="POSIX shared memory in /dev/shm")

#: A process that makes one segment, says its name and its owner's tag, and waits to be killed.
OWNER_SCRIPT = """
import sys, time
from service.segments import SegmentOwner
owner = SegmentOwner()
shm = owner.create(4096)
print(owner.tag, shm.name, flush=True)
time.sleep(120)
"""


#: A process that makes a multiprocessing lock (a named semaphore under spawn) within its owner's
#: naming, says its tag, and waits to be killed.
SEMAPHORE_SCRIPT = """
import multiprocessing, time
from service.segments import SegmentOwner
owner = SegmentOwner()
with owner.naming_semaphores():
    lock = multiprocessing.get_context("spawn").Lock()
outside = multiprocessing.get_context("spawn").Lock()
print(owner.tag, flush=True)
time.sleep(120)
"""


def shm_names() -> set[str]:
    return set(os.listdir(SHM_DIR))


@pytest.fixture
def owners():
    """Owners of this test; their segments unlinked and their tags given up at the end."""
    made: list[tuple[SegmentOwner, list]] = []

    def make() -> tuple[SegmentOwner, list]:
        owner = SegmentOwner()
        made.append((owner, segments := []))
        return owner, segments

    yield make
    for owner, segments in made:
        for shm in segments:
            shm.close()
            try:
                shm.unlink()
            except FileNotFoundError:
                pass
        owner.close()


def killed_owner(script: str = OWNER_SCRIPT) -> list[str]:
    """What an owner said (its tag, and for OWNER_SCRIPT its segment's name), once it has been
    SIGKILLed with everything it started, multiprocessing's resource tracker among them: nothing of
    it is left to unlink its segments and semaphores."""
    child = subprocess.Popen(
        [sys.executable, "-c", script],
        stdout=subprocess.PIPE,
        env={**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)},
    )
    assert child.stdout is not None
    said = child.stdout.readline().decode().split()
    for pid in descendants(child.pid):
        os.kill(pid, signal.SIGKILL)
    child.kill()
    child.wait(timeout=10)
    return said


def test_a_dead_owners_segments_are_swept_and_a_live_owners_kept(owners):
    dead_tag, dead_segment = killed_owner()
    assert {dead_segment, f"{dead_tag}.lock"} <= shm_names()  # left behind, as after a crash
    sweeper, sweeper_segments = owners()
    other, other_segments = owners()  # alive, in this very process: its lock holds
    sweeper_segments.append(sweeper.create(4096))
    other_segments.append(other.create(4096))

    swept = sweeper.sweep()
    assert dead_segment in swept
    assert not [n for n in swept if n.startswith((f"{sweeper.tag}_", f"{other.tag}_"))]
    names = shm_names()
    assert dead_segment not in names and f"{dead_tag}.lock" not in names
    assert {sweeper_segments[0].name, other_segments[0].name, f"{other.tag}.lock"} <= names
    assert sweeper.tag and other.tag and sweeper.tag != other.tag
    assert sweeper_segments[0].name.startswith(f"dw{os.getpid()}_")


def test_segments_outliving_a_closed_owner_are_swept(owners):
    """An owner gives up its tag once it has released its segments; one it could not release (a view
    of it was alive) is the next start's to unlink."""
    closed, _ = owners()
    left = closed.create(4096)
    closed.close()
    left.close()
    sweeper, _ = owners()
    assert left.name in sweeper.sweep()
    assert not Path(SHM_DIR, left.name).exists()


def test_an_owner_never_sweeps_its_own_segments(owners):
    owner, segments = owners()
    segments.append(owner.create(4096))
    assert segments[0].name not in owner.sweep()
    assert Path(SHM_DIR, segments[0].name).exists()


def test_a_dead_owners_named_semaphores_are_swept(owners):
    before = shm_names()
    (dead_tag,) = killed_owner(SEMAPHORE_SCRIPT)
    left = shm_names() - before
    named = {n for n in left if n.startswith(f"sem.{dead_tag}_mp-")}
    assert len(named) == 1, left  # the lock made within naming_semaphores
    sweeper, _ = owners()
    swept = sweeper.sweep()
    assert named <= set(swept)
    assert not (named | {f"{dead_tag}.lock"}) & shm_names()
    # The lock made outside the block, under multiprocessing's own name: not the sweep's.
    for name in left - named - {f"{dead_tag}.lock"}:
        assert name.startswith("sem.mp-") and name not in swept
        Path(SHM_DIR, name).unlink(missing_ok=True)


def test_naming_semaphores_puts_multiprocessing_s_prefix_back(owners):
    owner, _ = owners()
    config = multiprocessing.current_process()._config  # type: ignore[attr-defined]
    before = config["semprefix"]
    with owner.naming_semaphores():
        assert config["semprefix"] == f"/{owner.tag}_mp"
    assert config["semprefix"] == before
