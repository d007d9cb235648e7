"""Slow clients (api.md "Timeouts"), over real sockets against a real ``python -m service``: bodies
that stop (408, connection closed) and a body trickled past its deadline, while the service goes on
answering everyone else.  Headers that never end are the gateway's to bound (client_header_timeout)."""

from __future__ import annotations

import asyncio
import json
import time

import httpx
import pytest

from tests.service.test_faults import ServiceProcess

BODY_TIMEOUT_S = 1.0
BODY_DEADLINE_S = 3.0
#: How late a connection may be closed past its timeout on this shared machine, seconds.
SLACK_S = 2.5
CONNECTIONS = 200
TERRAIN = json.dumps({"heights_m": [[0.0, 1.0], [2.0, 3.0]]}).encode()

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def service(tmp_path_factory):
    s = ServiceProcess(
        tmp_path_factory.mktemp("slow-clients"),
        DOWNWIND_BODY_TIMEOUT_S=str(BODY_TIMEOUT_S),
        DOWNWIND_BODY_DEADLINE_S=str(BODY_DEADLINE_S),
        DOWNWIND_RATE_LIMIT="",  # 200 connections from one address are this test's, not an attack
    )
    yield s
    try:
        s.terminate(timeout_s=30)
    finally:
        s.kill()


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
