"""``python -m service`` / ``downwind-service``: uvicorn with the planner pool."""

from __future__ import annotations

import argparse
import logging
import textwrap


def configure_logging(level: str) -> None:
    """Log lines carry the request id (``rid=``)."""
    from service.middleware import RequestIdFilter  # the web framework: after the planners' spawn (main)

    handler = logging.StreamHandler()
    handler.addFilter(RequestIdFilter())
    handler.setFormatter(
        logging.Formatter("%(asctime)s %(levelname)s %(name)s rid=%(request_id)s %(message)s")
    )
    root = logging.getLogger("service")
    root.handlers[:] = [handler]
    root.setLevel(level.upper())
    root.propagate = False


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    """The command line: ``--host`` and ``--port`` over their ``DOWNWIND_*`` variables; ``--help``
    lists every setting, from :class:`service.settings.Settings`."""
    from service.settings import Settings

    settings = "\n".join(
        textwrap.fill(
            f"DOWNWIND_{name.upper()}: {field.description}",
            width=100,
            initial_indent="  ",
            subsequent_indent="    ",
        )
        for name, field in Settings.model_fields.items()
    )
    parser = argparse.ArgumentParser(
        prog="python -m service",
        description="Serve the Downwind planner (HTTP API v1) with its planner processes.",
        epilog=f'Every setting is an environment variable (README.md "Settings"):\n{settings}',
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--host", help="address to bind (default $DOWNWIND_HOST, else 127.0.0.1)")
    parser.add_argument("--port", type=int, help="port to bind (default $DOWNWIND_PORT, else 8000)")
    return parser.parse_args(argv)


def main(argv: list[str] | None = None) -> None:
    """Serve on DOWNWIND_HOST:DOWNWIND_PORT (default 127.0.0.1:8000), or the ``--host`` and
    ``--port`` given."""
    # Imported here, not above: a planner process (spawned) runs this module's top level as its main
    # before it starts, and needs none of them.
    from pydantic import ValidationError

    from service.execution.pool import PlannerPool
    from service.settings import Settings

    args = parse_args(argv)
    given = {"host": args.host, "port": args.port}
    overrides = {name: value for name, value in given.items() if value is not None}
    try:
        settings = Settings(**overrides)
    except ValidationError as exc:
        raise SystemExit(f"python -m service: invalid settings:\n{exc}") from None
    # The planner processes start first, from this thread (the event loop's: process.die_with_parent):
    # they import the core and load the kernel (a fresh install: compile it) while this process
    # imports the web framework and the routes, which is why those are imported only now.
    region = None
    if settings.dem:  # the region's modules (rasterio, Redis) only for a service with a region
        from service.region import RegionConfig

        region = RegionConfig.from_settings(settings)
    pool = PlannerPool(settings.workers, settings.queue_size, settings.worker_terrain_bytes, region=region)
    pool.spawn()
    import uvicorn

    from service.app import create_app
    from service.header_timeout import protocol_with_header_timeout

    configure_logging(settings.log_level)

    # One uvicorn process: the parallelism is the planner pool (DOWNWIND_WORKERS).  uvicorn's own
    # SIGTERM handling lets in-flight requests finish before the lifespan stops the pool.
    uvicorn.run(
        create_app(settings, pool=pool, own_pool=True),
        host=settings.host,
        port=settings.port,
        log_level=settings.log_level,
        access_log=False,
        timeout_graceful_shutdown=60,
        # Slow clients (api.md "Timeouts"): uvicorn has no header timeout, so its protocol is wrapped in
        # one (service.header_timeout); the body is bounded in the middleware (408).
        http=protocol_with_header_timeout(settings.header_timeout_s) if settings.header_timeout_s else "auto",
        timeout_keep_alive=settings.keep_alive_s,
        # The client address that the per-address rate limits count: a trusted gateway's X-Forwarded-For.
        proxy_headers=True,
        forwarded_allow_ips=settings.forwarded_allow_ips,
    )


if __name__ == "__main__":
    main()
