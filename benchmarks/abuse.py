"""The service under a hostile client: a burst of GETs, a key guesser and slow clients, against a real
``python -m service`` (default settings, API keys set), with the figures the limits are judged by.
Then what a rate limit costs a request, in-process, as the ratio of the time per request with the
limits on to the time with them off, measured alternately.  Not a test: it prints tables.

    taskset -c 0 python -m benchmarks.abuse [--redis-url redis://127.0.0.1:6379/0] [--body-timeout-s 5]

Targets: of 1000 GETs in one second with one key, 600 (DOWNWIND_RATE_LIMIT) pass and the rest answer
429; of 300 wrong keys, 20 (DOWNWIND_AUTH_FAIL_LIMIT) answer 401 and the rest 429; 200 connections
that sent headers and half a body are all answered 408 and closed within the body timeout (+ 1 s),
while the service answers others; the limits cost a request less than 10 %.
"""

from __future__ import annotations

import argparse
import asyncio
import statistics
import time
from collections import Counter

import httpx

from benchmarks._processes import start_service
from service.app import create_app
from service.execution.pool import PlannerPool
from service.settings import Settings

KEY, SLOW_KEY = "bench-key", "slow-key"


async def burst(url: str, n: int, seconds: float, headers_of) -> tuple[Counter, float]:
    """``n`` GETs of /v1/region spread over ``seconds`` on 20 connections; their statuses and the time."""
    statuses: Counter = Counter()
    began = time.perf_counter()
    async with httpx.AsyncClient(base_url=url, timeout=30, limits=httpx.Limits(max_connections=20)) as c:

        async def one(i: int) -> None:
            await asyncio.sleep(i * seconds / n)
            statuses[(await c.get("/v1/region", headers=headers_of(i))).status_code] += 1

        await asyncio.gather(*(one(i) for i in range(n)))
    return statuses, time.perf_counter() - began


async def slow_bodies(port: int, n: int, timeout_s: float, url: str) -> dict[str, float | int]:
    """``n`` connections that send headers and half a body; how they end, and a request meanwhile."""
    body = b'{"heights_m": [[0.0, 1.0], [2.0, 3.0]]}'
    head = (
        f"POST /v1/terrains HTTP/1.1\r\nHost: bench\r\nX-API-Key: {SLOW_KEY}\r\nX-Forwarded-For: 10.0.0.3\r\n"
        f"Content-Type: application/json\r\nContent-Length: {len(body)}\r\n\r\n"
    ).encode()
    opened = [await asyncio.open_connection("127.0.0.1", port) for _ in range(n)]
    sent = time.monotonic()
    for _, w in opened:
        w.write(head + body[: len(body) // 2])
    async with httpx.AsyncClient(base_url=url, timeout=30) as c:
        t = time.perf_counter()
        meanwhile = (await c.get("/healthz")).status_code
        meanwhile_ms = (time.perf_counter() - t) * 1000

    async def end(reader: asyncio.StreamReader) -> tuple[bool, float]:
        data = b""
        try:
            async with asyncio.timeout(timeout_s + 30):
                while chunk := await reader.read(65536):
                    data += chunk
        except TimeoutError:
            return False, float("inf")
        return data.startswith(b"HTTP/1.1 408"), time.monotonic() - sent

    ends = await asyncio.gather(*(end(r) for r, _ in opened))
    for _, w in opened:
        w.close()
    closed = [t for _, t in ends if t != float("inf")]
    return {
        "connections": n,
        "answered 408": sum(ok for ok, _ in ends),
        "closed": len(closed),
        "last closed after s": max(closed) if closed else float("inf"),
        "healthz meanwhile": meanwhile,
        "healthz meanwhile ms": meanwhile_ms,
    }


async def cost(redis_url: str | None, rounds: int, per_round: int) -> list[tuple[str, float, float]]:
    """Time per /v1 request with the limits on and off, alternately, in-process (no sockets)."""
    pool = PlannerPool(size=1, queue_size=4)
    await pool.start()
    out = []
    try:
        for store in ["memory"] + (["redis"] if redis_url else []):
            times: dict[bool, list[float]] = {True: [], False: []}
            apps = {}
            for on in (True, False):
                settings = Settings(
                    workers=1,
                    api_keys=[KEY],
                    redis_url=redis_url if store == "redis" else None,
                    rate_limit="1000000/minute" if on else "",
                    auth_fail_limit="1000000/minute" if on else "",
                )
                app = create_app(settings, pool=pool)
                ctx = app.router.lifespan_context(app)
                await ctx.__aenter__()
                client = httpx.AsyncClient(transport=httpx.ASGITransport(app=app), base_url="http://b")
                apps[on] = (app, ctx, client)
            for _ in range(rounds):
                for on in (True, False):
                    client = apps[on][2]
                    t = time.perf_counter()
                    for _ in range(per_round):
                        await client.get("/v1/region", headers={"X-API-Key": KEY})
                    times[on].append((time.perf_counter() - t) / per_round)
            for _, ctx, client in apps.values():
                await client.aclose()
                await ctx.__aexit__(None, None, None)
            on_us, off_us = statistics.median(times[True]) * 1e6, statistics.median(times[False]) * 1e6
            out.append((store, on_us, off_us))
    finally:
        await pool.close()
    return out


async def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--redis-url", default=None, help="a Redis for the shared limits (flushed keys only)")
    parser.add_argument("--body-timeout-s", type=float, default=5.0)
    parser.add_argument("--rounds", type=int, default=15)
    args = parser.parse_args()

    # Each phase is another client: the service trusts X-Forwarded-For from loopback (its default).
    env = {"DOWNWIND_API_KEYS": f"{KEY},{SLOW_KEY}", "DOWNWIND_BODY_TIMEOUT_S": str(args.body_timeout_s)}
    if args.redis_url:
        env["DOWNWIND_REDIS_URL"] = args.redis_url
    proc, url = start_service(env)
    port = int(url.rsplit(":", 1)[1])
    try:
        print(
            f"service {url}, {'Redis' if args.redis_url else 'memory'} limits, defaults 600/minute, 20/minute"
        )
        statuses, took = await burst(
            url, 1000, 1.0, lambda i: {"X-API-Key": KEY, "X-Forwarded-For": "10.0.0.1"}
        )
        print(f"1000 GETs in {took:.2f} s, one key:   {dict(sorted(statuses.items()))}")
        statuses, took = await burst(
            url, 300, 0.3, lambda i: {"X-API-Key": f"guess-{i}", "X-Forwarded-For": "10.0.0.2"}
        )
        print(f"300 wrong keys in {took:.2f} s:        {dict(sorted(statuses.items()))}")
        r = httpx.get(url + "/v1/region", headers={"X-API-Key": SLOW_KEY, "X-Forwarded-For": "10.0.0.2"})
        retry = r.headers.get("retry-after")
        print(f"another right key from the guessing address: {r.status_code} (Retry-After {retry})")
        slow = await slow_bodies(port, 200, args.body_timeout_s, url)
        print(f"slow bodies, DOWNWIND_BODY_TIMEOUT_S = {args.body_timeout_s:g}: {slow}")
    finally:
        proc.terminate()
        proc.wait(timeout=60)

    print("\nwhat the limits cost a /v1 request (in-process, medians of alternating rounds)")
    print("| store | limits on, µs | limits off, µs | on / off |")
    print("|---|---:|---:|---:|")
    for store, on_us, off_us in await cost(args.redis_url, args.rounds, 200):
        print(f"| {store} | {on_us:.0f} | {off_us:.0f} | {on_us / off_us:.2f} |")


if __name__ == "__main__":
    asyncio.run(main())
