"""``downwind-worker``: run the units of async jobs, on any machine that reaches the broker and the store.

    DOWNWIND_REDIS_URL=redis://redis:6379/0 downwind-worker --processes 4

It is dramatiq's worker (its CLI, with this service's broker): ``--processes``
plain processes, each with ``--threads`` worker threads (default 1: the search
kernel holds the GIL, so processes are what scale).  Each process loads the
kernel once.  SIGTERM (or Ctrl-C) stops taking units, finishes the ones in
hand and exits; units fetched but not started go back to the queue.  A
SIGKILLed or crashed worker's units are redelivered to another worker after
``DOWNWIND_JOB_HEARTBEAT_TIMEOUT_S``.
"""

from __future__ import annotations

import argparse
import os
import sys

from pydantic import ValidationError

from service.settings import Settings


def _default_processes() -> int:
    value = os.environ.get("DOWNWIND_WORKERS")
    return int(value) if value else (os.cpu_count() or 1)


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="downwind-worker",
        description="Run the units of Downwind's async jobs (batch, matrix) from the job broker. "
        "Settings are DOWNWIND_* environment variables; DOWNWIND_REDIS_URL is required, "
        "DOWNWIND_BROKER_URL defaults to it.",
    )
    p.add_argument(
        "--processes",
        "-p",
        type=int,
        default=_default_processes(),
        help="worker processes (default: DOWNWIND_WORKERS, else the core count)",
    )
    p.add_argument("--threads", "-t", type=int, default=1, help="worker threads per process (default: 1)")
    p.add_argument(
        "--shutdown-timeout-s",
        type=float,
        default=600.0,
        help="on SIGTERM, how long the units in hand may take to finish (default: 600)",
    )
    p.add_argument("--verbose", "-v", action="count", default=0, help="more log output")
    return p


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    if args.processes < 1 or args.threads < 1:
        print("downwind-worker: --processes and --threads must be at least 1", file=sys.stderr)
        return 2
    try:
        settings = Settings()
    except ValidationError as exc:
        print(f"downwind-worker: invalid DOWNWIND_* settings:\n{exc}", file=sys.stderr)
        return 2
    if not settings.redis_url:
        print(
            "downwind-worker: DOWNWIND_REDIS_URL is not set; the worker loads terrains from the Redis store "
            "and stores plans there (DOWNWIND_BROKER_URL defaults to it)",
            file=sys.stderr,
        )
        return 2
    # The worker processes read the settings again (execution.queue.configure): the broker URL goes along.
    os.environ["DOWNWIND_BROKER_URL"] = settings.broker_url or settings.redis_url

    from dramatiq import cli  # after the checks: it is a heavier import

    dramatiq_argv = [
        "service.execution.queue:configure",
        "--processes",
        str(args.processes),
        "--threads",
        str(args.threads),
        "--worker-shutdown-timeout",
        str(int(args.shutdown_timeout_s * 1000)),
        *(["-" + "v" * args.verbose] if args.verbose else []),
        "--path",  # nothing added to sys.path: the installed service is what runs
    ]
    return cli.main(cli.make_argument_parser().parse_args(dramatiq_argv)) or 0


if __name__ == "__main__":
    sys.exit(main())
