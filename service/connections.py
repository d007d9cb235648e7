"""uvicorn's HTTP protocol with a header timeout, which uvicorn lacks.

uvicorn arms its keep-alive timer only after a response and disarms it at the next byte, so a
client that opens a connection and sends its headers slowly (or never finishes them) holds the
connection for ever.  This protocol closes a connection whose request headers have not ended
``header_timeout_s`` after the connection opened or its previous response ended.  The body is the
middleware's affair (DOWNWIND_BODY_TIMEOUT_S, answered 408 there).  A gateway in front bounds the
same (nginx's ``client_header_timeout``); this holds without one.
"""

from __future__ import annotations

import asyncio

from uvicorn.protocols.http.httptools_impl import HttpToolsProtocol


class HeaderTimeoutProtocol(HttpToolsProtocol):
    """:class:`HttpToolsProtocol` that closes a connection whose headers take over ``header_timeout_s``
    seconds (set on a subclass by :func:`with_header_timeout`)."""

    header_timeout_s: float = 10.0

    def connection_made(self, transport: asyncio.Transport) -> None:  # type: ignore[override]
        super().connection_made(transport)
        self._header_timer: asyncio.TimerHandle | None = None
        self._arm_header_timer()

    def on_headers_complete(self) -> None:
        self._disarm_header_timer()
        super().on_headers_complete()

    def on_response_complete(self) -> None:
        super().on_response_complete()
        if not self.transport.is_closing():
            self._arm_header_timer()  # the next request's headers get the same time

    def connection_lost(self, exc: Exception | None) -> None:
        self._disarm_header_timer()
        super().connection_lost(exc)

    def _arm_header_timer(self) -> None:
        self._disarm_header_timer()
        self._header_timer = self.loop.call_later(self.header_timeout_s, self._header_timeout)

    def _disarm_header_timer(self) -> None:
        timer = getattr(self, "_header_timer", None)
        if timer is not None:
            timer.cancel()
            self._header_timer = None

    def _header_timeout(self) -> None:
        self._header_timer = None
        # A request still running (pipelined, its headers already read) is not waiting for headers.
        running = self.cycle is not None and not self.cycle.response_complete
        if not running and not self.transport.is_closing():
            self.transport.close()


def with_header_timeout(header_timeout_s: float) -> type[HeaderTimeoutProtocol]:
    """The protocol class to hand uvicorn (``http=``) for this header timeout, in seconds."""
    return type("HeaderTimeoutProtocol", (HeaderTimeoutProtocol,), {"header_timeout_s": header_timeout_s})
