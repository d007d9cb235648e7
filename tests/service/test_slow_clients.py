"""Slow clients (api.md "Timeouts"), over real sockets against a real ``python -m service``: headers
that never end (the connection closed, on its first request and on a later one), bodies that stop
(408, connection closed) and a body trickled past its deadline, while the service goes on answering
everyone else; and kept-alive connections, idle or busy, that the header timeout must leave alone."""

from __future__ import annotations

import asyncio
import json
import time

import httpx
import pytest

from tests.service.test_faults import ServiceProcess

BODY_TIMEOUT_S = 1.0
BODY_DEADLINE_S = 3.0
HEADER_TIMEOUT_S = 1.5
#: Longer than the header timeout, so that an idle connection shows which of the two governs it.
KEEP_ALIVE_S = 4
#: How late a connection may be closed past its timeout on this shared machine, seconds.
SLACK_S = 2.5
CONNECTIONS = 200
TERRAIN = json.dumps({"heights_m": [[0.0, 1.0], [2.0, 3.0]]}).encode()

pytestmark = pytest.mark.slow


def _running(tmp_path_factory, **body_timers: str):
    s = ServiceProcess(
        tmp_path_factory.mktemp("slow-clients"),
        DOWNWIND_HEADER_TIMEOUT_S=str(HEADER_TIMEOUT_S),
        DOWNWIND_KEEP_ALIVE_S=str(KEEP_ALIVE_S),
        DOWNWIND_RATE_LIMIT="",  # 200 connections from one address are this test's, not an attack
        **body_timers,
    )
    yield s
    try:
        s.terminate(timeout_s=30)
    finally:
        s.kill()


@pytest.fixture(scope="module")
def service(tmp_path_factory):
    yield from _running(
        tmp_path_factory,
        DOWNWIND_BODY_TIMEOUT_S=str(BODY_TIMEOUT_S),
        DOWNWIND_BODY_DEADLINE_S=str(BODY_DEADLINE_S),
    )


@pytest.fixture(scope="module")
def busy_service(tmp_path_factory):
    """The same timeouts for headers and keep-alive, the body's at their defaults: with 800 requests at
    once on two shared cores, a body part can wait over a second to be read, and this module's 1 s body
    timeout then answers 408, which is the body's timer and not the header timeout under test."""
    yield from _running(tmp_path_factory)


def post_head(length: int) -> bytes:
    return (
        f"POST /v1/terrains HTTP/1.1\r\nHost: downwind.test\r\nContent-Type: application/json\r\n"
        f"Content-Length: {length}\r\n\r\n"
    ).encode()


async def read_to_close(reader: asyncio.StreamReader, within_s: float) -> tuple[bytes, float]:
    """Everything the service sends until it closes the connection, and when it closed it
    (``time.monotonic()``); TimeoutError if it keeps the connection past ``within_s``."""
    data = b""
    async with asyncio.timeout(within_s):
        while chunk := await reader.read(65536):
            data += chunk
    return data, time.monotonic()


async def others_are_served(url: str) -> float:
    """When a liveness check and a terrain upload, asked while the slow clients hold on, were answered
    (``time.monotonic()``)."""
    async with httpx.AsyncClient(base_url=url, timeout=10) as c:
        assert (await c.get("/healthz")).status_code == 200
        r = await c.post("/v1/terrains", content=TERRAIN, headers={"Content-Type": "application/json"})
        assert r.status_code in (200, 201), r.text
    return time.monotonic()


async def test_bodies_that_stop_half_way_are_answered_408_and_closed(service):
    opened = [await asyncio.open_connection("127.0.0.1", service.port) for _ in range(CONNECTIONS)]
    sent = time.monotonic()
    for _, writer in opened:
        writer.write(post_head(len(TERRAIN)) + TERRAIN[: len(TERRAIN) // 2])
    await asyncio.gather(*(writer.drain() for _, writer in opened))
    served = await others_are_served(service.url)
    answers = await asyncio.gather(*(read_to_close(reader, BODY_TIMEOUT_S + SLACK_S) for reader, _ in opened))
    for data, closed in answers:
        head, _, body = data.partition(b"\r\n\r\n")
        assert head.startswith(b"HTTP/1.1 408"), data[:200]
        assert b"application/problem+json" in head.lower()
        problem = json.loads(body)
        assert problem["code"] == "request_timeout" and problem["setting"] == "DOWNWIND_BODY_TIMEOUT_S"
        assert BODY_TIMEOUT_S - 0.1 <= closed - sent <= BODY_TIMEOUT_S + SLACK_S
    assert served < min(closed for _, closed in answers), "the others waited for the slow clients"
    for _, writer in opened:
        writer.close()


async def test_a_body_trickled_past_its_deadline_is_answered_408(service):
    body = b" " * 100 + TERRAIN  # JSON allows leading blanks: a valid body, if it ever arrived
    reader, writer = await asyncio.open_connection("127.0.0.1", service.port)
    writer.write(post_head(len(body)))
    sent = time.monotonic()
    answered = asyncio.create_task(read_to_close(reader, BODY_DEADLINE_S + SLACK_S))
    for byte in body:
        if answered.done():
            break
        writer.write(bytes([byte]))  # each well within the body timeout of the one before
        try:
            await writer.drain()
        except ConnectionError:
            break
        await asyncio.sleep(BODY_TIMEOUT_S / 3)
    data, closed = await answered
    assert data.startswith(b"HTTP/1.1 408"), data[:200]
    assert json.loads(data.partition(b"\r\n\r\n")[2])["setting"] == "DOWNWIND_BODY_DEADLINE_S"
    assert BODY_DEADLINE_S - 0.1 <= closed - sent <= BODY_DEADLINE_S + SLACK_S
    writer.close()


async def test_a_body_slow_but_within_its_limits_is_served(service):
    reader, writer = await asyncio.open_connection("127.0.0.1", service.port)
    writer.write(post_head(len(TERRAIN)))
    third = len(TERRAIN) // 3
    for part in (TERRAIN[:third], TERRAIN[third : 2 * third], TERRAIN[2 * third :]):
        await asyncio.sleep(BODY_TIMEOUT_S / 2)
        writer.write(part)
        await writer.drain()
    head = await reader.readuntil(b"\r\n\r\n")
    assert head.startswith((b"HTTP/1.1 200", b"HTTP/1.1 201")), head
    writer.close()


HEALTHZ = b"GET /healthz HTTP/1.1\r\nHost: downwind.test\r\n\r\n"
HALF_HEAD = b"GET /healthz HTTP/1.1\r\nHost: downwind.test\r\nX-Request-ID: half-"


async def exchange(reader: asyncio.StreamReader, writer: asyncio.StreamWriter, request: bytes) -> bytes:
    """Send one request on a kept-alive connection and read its whole response; its status line."""
    writer.write(request)
    await writer.drain()
    async with asyncio.timeout(10):
        head = await reader.readuntil(b"\r\n\r\n")
        fields = (line.partition(b":") for line in head.split(b"\r\n")[1:])
        length = next(int(value) for name, _, value in fields if name.strip().lower() == b"content-length")
        await reader.readexactly(length)
    assert b"connection: close" not in head.lower(), head
    return head.split(b"\r\n", 1)[0]


async def test_headers_that_stop_half_way_are_closed(service):
    # A connection's header clock starts when it opens: none may close before its own timeout (so the
    # lower bound counts from before the first opened), nor long after the last opened's.
    began = time.monotonic()
    opened = [await asyncio.open_connection("127.0.0.1", service.port) for _ in range(CONNECTIONS)]
    for _, writer in opened[: CONNECTIONS // 2]:
        writer.write(HALF_HEAD)  # the other half sends nothing at all
    await asyncio.gather(*(writer.drain() for _, writer in opened))
    sent = time.monotonic()
    served = await others_are_served(service.url)
    answers = await asyncio.gather(
        *(read_to_close(reader, HEADER_TIMEOUT_S + SLACK_S) for reader, _ in opened)
    )
    for data, closed in answers:
        assert data == b""  # closed, not answered: the request never was one
        assert closed - began >= HEADER_TIMEOUT_S - 0.1
        assert closed - sent <= HEADER_TIMEOUT_S + SLACK_S
    assert served < min(closed for _, closed in answers), "the others waited for the slow clients"
    for _, writer in opened:
        writer.close()


async def test_a_later_request_on_a_kept_alive_connection_is_bounded_from_its_first_byte(service):
    reader, writer = await asyncio.open_connection("127.0.0.1", service.port)
    assert await exchange(reader, writer, HEALTHZ) == b"HTTP/1.1 200 OK"
    await asyncio.sleep(HEADER_TIMEOUT_S)  # idle, under the keep-alive timeout: not counted
    writer.write(HALF_HEAD)
    await writer.drain()
    sent = time.monotonic()
    data, closed = await read_to_close(reader, HEADER_TIMEOUT_S + SLACK_S)
    assert data == b""
    assert HEADER_TIMEOUT_S - 0.1 <= closed - sent <= HEADER_TIMEOUT_S + SLACK_S
    writer.close()


async def test_an_idle_kept_alive_connection_is_closed_by_the_keep_alive_timeout(service):
    reader, writer = await asyncio.open_connection("127.0.0.1", service.port)
    assert await exchange(reader, writer, HEALTHZ) == b"HTTP/1.1 200 OK"
    answered = time.monotonic()
    data, closed = await read_to_close(reader, KEEP_ALIVE_S + SLACK_S)
    assert data == b""
    assert KEEP_ALIVE_S - 0.1 <= closed - answered <= KEEP_ALIVE_S + SLACK_S
    writer.close()


async def test_headers_slow_but_within_the_timeout_are_served(service):
    reader, writer = await asyncio.open_connection("127.0.0.1", service.port)
    for part in (HEALTHZ[:10], HEALTHZ[10:25], HEALTHZ[25:]):
        await asyncio.sleep(HEADER_TIMEOUT_S / 4)
        writer.write(part)
        await writer.drain()
    assert await exchange(reader, writer, b"") == b"HTTP/1.1 200 OK"
    writer.close()


async def test_one_connection_is_kept_alive_across_many_requests_and_pauses(service):
    """300 requests on one socket, some after pauses longer than the header timeout (but under the
    keep-alive timeout): every one answered on the same connection, none told to close it."""
    reader, writer = await asyncio.open_connection("127.0.0.1", service.port)
    upload = post_head(len(TERRAIN)) + TERRAIN
    for i in range(300):
        status = await exchange(reader, writer, upload if i % 3 == 0 else HEALTHZ)
        assert status in (b"HTTP/1.1 200 OK", b"HTTP/1.1 201 Created"), (i, status)
        if i in (10, 150):
            await asyncio.sleep(HEADER_TIMEOUT_S + 0.5)
    writer.close()


async def test_kept_alive_connections_under_concurrent_load_all_succeed(busy_service):
    """20 httpx clients of at most 2 kept-alive connections each, 40 requests each, all at once: no
    request fails (each client's connections carry about 20 requests one after another)."""

    async def one_client() -> list[int]:
        transport = httpx.AsyncHTTPTransport(limits=httpx.Limits(max_connections=2))
        async with httpx.AsyncClient(base_url=busy_service.url, timeout=20, transport=transport) as c:

            async def one(i: int) -> int:
                if i % 4 == 0:
                    r = await c.post(
                        "/v1/terrains", content=TERRAIN, headers={"Content-Type": "application/json"}
                    )
                else:
                    r = await c.get("/healthz")
                return r.status_code

            return list(await asyncio.gather(*(one(i) for i in range(40))))

    statuses = [s for client in await asyncio.gather(*(one_client() for _ in range(20))) for s in client]
    assert len(statuses) == 800 and set(statuses) <= {200, 201}, sorted(set(statuses))
