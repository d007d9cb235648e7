"""Every Redis key the service writes, in one place.

Keys are namespaced and versioned under :data:`PREFIX`, so that a new value
format takes new keys instead of misreading old values:

- ``downwind:v1:terrain:{terrain_id}``: a terrain (:mod:`service.codec` bytes), in the store;
- ``downwind:v1:deleted:{terrain_id}``: a terrain's tombstone, so that processes holding a
  copy stop using it;
- ``downwind:v1:wind:{wind_id}``: a gridded wind field (:mod:`service.codec` bytes), in the store;
- ``downwind:v1:plan:{plan_id}``: a plan's response body, with the plan TTL;
- ``downwind:v1:tile:...``: a region's voxel tile (:func:`core.region.tile_key`, which the
  tile's own header repeats, so that a value under another tile's key is a miss);
- ``downwind:v1:job:{job_id}``, ``...:units``, ``...:results``: an async job, on the broker;
- ``downwind:v1:dramatiq:*``: the job queue's own keys (dramatiq's namespace), on the broker;
- ``downwind:v1:ratelimit:*``: the rate limits' counters, per client and window, in the store.
"""

from __future__ import annotations

PREFIX = "downwind:v1:"

#: dramatiq's namespace for the job queue's keys.
QUEUE_NAMESPACE = f"{PREFIX}dramatiq"


def terrain_key(terrain_id: str) -> str:
    """Store key of a terrain."""
    return f"{PREFIX}terrain:{terrain_id}"


def wind_key(wind_id: str) -> str:
    """Store key of a gridded wind field."""
    return f"{PREFIX}wind:{wind_id}"


def tombstone_key(terrain_id: str) -> str:
    """Store key marking a deleted terrain (its presence, not its value, is what counts)."""
    return f"{PREFIX}deleted:{terrain_id}"


def plan_key(plan_id: str) -> str:
    """Store key of a plan."""
    return f"{PREFIX}plan:{plan_id}"


def job_key(job_id: str) -> str:
    """The job's record (a hash)."""
    return f"{PREFIX}job:{job_id}"


def units_key(job_id: str) -> str:
    """The job's units, JSON by index (a hash; dropped when the job finishes)."""
    return f"{PREFIX}job:{job_id}:units"


def results_key(job_id: str) -> str:
    """The job's unit results, JSON by index (a hash)."""
    return f"{PREFIX}job:{job_id}:results"


#: Prefix of the rate limits' counters (:mod:`service.ratelimit`; the `limits` library names the rest).
RATE_LIMIT_PREFIX = f"{PREFIX}ratelimit"
