"""A header timeout for uvicorn, which has none: a connection whose request headers do not all arrive
within ``DOWNWIND_HEADER_TIMEOUT_S`` seconds is closed (api.md "Timeouts").

Without it a client reaching the service directly (no gateway with nginx's ``client_header_timeout``)
can open connections and send a few header bytes on each, and hold every one of them for as long as
it likes: uvicorn's keep-alive timer stops at the first byte of a request and nothing else is armed
until the headers end.

The clock runs while the service waits for a request's head:

- the first request of a connection: from the connection's opening until its headers end;
- every later request of a kept-alive connection: from the first byte of it until its headers end.

Between two requests an idle connection sends nothing, and uvicorn's keep-alive timeout
(``DOWNWIND_KEEP_ALIVE_S``) alone governs it.  The body is not this timer's: the middleware bounds it
(``DOWNWIND_BODY_TIMEOUT_S``, ``DOWNWIND_BODY_DEADLINE_S``, answered 408).

The connection is closed without a response, as nginx does for its ``client_header_timeout``: the
request is not yet a request, and a client that half-sent its head is not reading.  If a previous
response on the connection (HTTP pipelining) is still being made, that response is finished first and
the connection closed after it.

A request that does not parse as HTTP/1.1 (a broken request line or header, a negative or unreadable
``Content-Length``) is answered, as uvicorn does, with a 400 and the connection closed, but as the
problem+json ``malformed_body`` that api.md promises for every error rather than uvicorn's plain text.
"""

from __future__ import annotations

import asyncio
import json
from typing import Any, ClassVar

from uvicorn.protocols.http.httptools_impl import STATUS_LINE, HttpToolsProtocol

from service.errors import PROBLEM_JSON, ApiError

#: The answer to a request that is not HTTP/1.1 (its head is all there is to go by: no request id).
_UNPARSABLE = json.dumps(
    ApiError("malformed_body", "the request does not parse as HTTP/1.1").body(), separators=(",", ":")
).encode()


class HeaderTimeoutProtocol(HttpToolsProtocol):
    """uvicorn's httptools protocol with a header timeout of :attr:`header_timeout_s` seconds.

    Built by :func:`protocol_with_header_timeout`, which sets the timeout; uvicorn takes the class as
    its ``http=`` and makes one per connection.
    """

    header_timeout_s: ClassVar[float] = 10.0

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._header_timer: asyncio.TimerHandle | None = None
        # True while the next bytes belong to a request's head (the request line and headers): from
        # the connection's opening, and again from the end of each request's body.
        self._awaiting_head = True

    # Connection events

    def connection_made(self, transport: asyncio.Transport) -> None:  # type: ignore[override]
        super().connection_made(transport)
        self._arm_header_timer()  # the first request: counted from the opening

    def connection_lost(self, exc: Exception | None) -> None:
        self._disarm_header_timer()
        super().connection_lost(exc)

    def data_received(self, data: bytes) -> None:
        # The first byte of a later request ends the idle wait (uvicorn cancels its keep-alive timer
        # in super().data_received) and starts this one.  Arming here, not only at on_message_begin,
        # also covers bytes that never begin a message (blank lines the parser skips).
        if self._awaiting_head:
            self._arm_header_timer()
        super().data_received(data)

    # httptools parser callbacks

    def on_headers_complete(self) -> None:
        self._awaiting_head = False
        self._disarm_header_timer()
        super().on_headers_complete()

    def on_message_complete(self) -> None:
        super().on_message_complete()
        self._awaiting_head = True  # armed again by the next byte, not by the idle wait before it

    def send_400_response(self, msg: str) -> None:
        # uvicorn's own answer to a request its parser refuses, in api.md's problem+json (uvicorn logs
        # ``msg``; it says no more than the problem's detail).
        content = [STATUS_LINE[400]]
        for name, value in self.server_state.default_headers:
            content.extend([name, b": ", value, b"\r\n"])
        content.extend(
            [
                b"content-type: " + PROBLEM_JSON.encode() + b"\r\n",
                b"content-length: " + str(len(_UNPARSABLE)).encode() + b"\r\n",
                b"connection: close\r\n",
                b"\r\n",
                _UNPARSABLE,
            ]
        )
        self.transport.write(b"".join(content))
        self.transport.close()

    # The timer

    def _arm_header_timer(self) -> None:
        if self._header_timer is None:
            self._header_timer = self.loop.call_later(self.header_timeout_s, self._header_timed_out)

    def _disarm_header_timer(self) -> None:
        if self._header_timer is not None:
            self._header_timer.cancel()
            self._header_timer = None

    def _header_timed_out(self) -> None:
        self._header_timer = None
        if self.transport.is_closing():
            return
        if self.cycle is not None and not self.cycle.response_complete:
            # A pipelined request's head stalled behind a response still being made: let that
            # response finish, then close (uvicorn closes after a response without keep-alive).
            self.cycle.keep_alive = False
            return
        self.transport.close()


def protocol_with_header_timeout(timeout_s: float) -> type[HeaderTimeoutProtocol]:
    """The protocol class to give uvicorn's ``http=``: :class:`HeaderTimeoutProtocol` with a header
    timeout of ``timeout_s`` seconds (> 0)."""
    if timeout_s <= 0:
        raise ValueError(f"a header timeout must be positive, not {timeout_s!r} s")
    return type("HeaderTimeoutProtocol", (HeaderTimeoutProtocol,), {"header_timeout_s": timeout_s})
