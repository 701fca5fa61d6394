"""The view's front door: caps the clients and bounds what each one may hold in memory.

foxglove-sdk's server (behind it, on a private loopback port) keeps up to 1,024 messages per
client, whatever their size, and its Python API tells nothing of clients or drops: a few
stalled apps on a busy stack held gigabytes.  The gate is a WebSocket relay (``websockets``)
on the public address: one upstream connection to the SDK server per client, so the handshake
(subprotocols, refusals) is the SDK's own, and each client's outgoing messages wait in a
queue of at most ``queue_bytes``.

* Over the cap: ``max_clients`` connected clients; one more gets HTTP 503 with one line.
* A full queue drops its **oldest** message data (binary opcode 1, and server time, opcode 2):
  the view shows live state, so the newest poses and scenes are the ones worth sending, as
  with a keep-last history.  Control messages (JSON: advertise, status; other binary replies)
  are never dropped.  Drops are counted per client: one line when a client starts to fall
  behind, and its totals when it leaves.
* A client that took nothing for ``stall_timeout`` s while messages waited is disconnected
  (its socket aborted), which frees its queue.
* ``server_info`` (optional) rewrites each ``serverInfo`` the SDK sends (its Python API sets
  no metadata: the view adds ``ROS_DISTRO`` there, and offers ``time`` only while the stack
  has a clock).
"""
from __future__ import annotations

import asyncio
import json
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from http import HTTPStatus
from typing import Any

from websockets.asyncio.client import ClientConnection, connect
from websockets.asyncio.server import Server, ServerConnection, serve
from websockets.exceptions import ConnectionClosed, InvalidStatus
from websockets.http11 import Request, Response

#: Server binary opcodes whose messages may be dropped: message data, time.
DROPPABLE_OPCODES = (0x01, 0x02)
#: The largest message a client may send (goals are a few hundred bytes).
CLIENT_MAX_MESSAGE = 1 << 20
MIB = 1 << 20


@dataclass
class ClientQueue:
    """One client's outgoing messages: at most ``limit`` bytes of droppable ones (oldest
    dropped first); control messages always kept."""

    limit: int
    items: deque[tuple[str | bytes, bool]] = field(default_factory=deque)
    size: int = 0
    dropped: int = 0
    dropped_bytes: int = 0

    @staticmethod
    def droppable(message: str | bytes) -> bool:
        return isinstance(message, bytes) and bool(message) and message[0] in DROPPABLE_OPCODES

    def put(self, message: str | bytes) -> int:
        """Queue ``message``; the number of older messages dropped to make room."""
        self.items.append((message, self.droppable(message)))
        self.size += len(message)
        dropped = 0
        while self.size > self.limit and len(self.items) > 1:
            index = next((i for i, (_, d) in enumerate(self.items) if d), None)
            if index is None or index == len(self.items) - 1:   # only control, or the newest
                break
            old, _ = self.items[index]
            del self.items[index]
            self.size -= len(old)
            self.dropped += 1
            self.dropped_bytes += len(old)
            dropped += 1
        return dropped

    def get(self) -> str | bytes:
        message, _ = self.items.popleft()
        self.size -= len(message)
        return message


class Gate:
    """The relay in front of the SDK server: its own asyncio loop on a daemon thread."""

    def __init__(self, host: str, port: int, upstream_port: int, max_clients: int, queue_bytes: int,
                 stall_timeout: float, say: Callable[[str], None],
                 server_info: Callable[[dict[str, Any]], dict[str, Any]] | None = None) -> None:
        self.upstream = f"ws://127.0.0.1:{upstream_port}"
        self.server_info = server_info
        self.max_clients = max_clients
        self.queue_bytes = queue_bytes
        self.stall_timeout = stall_timeout
        self.say = say
        self.clients: dict[int, dict[str, Any]] = {}     # number -> what /diagnostics reports
        self.refused = 0
        self._count = 0
        self._pending: dict[ServerConnection, ClientConnection] = {}
        self._lock = threading.Lock()
        self._loop = asyncio.new_event_loop()
        self._server: Server | None = None
        started: list[BaseException | None] = []
        ready = threading.Event()

        async def listen() -> Server:
            return await serve(self._handle, host, port, process_request=self._admit,
                               select_subprotocol=self._subprotocol, compression=None,
                               max_size=CLIENT_MAX_MESSAGE)

        def run() -> None:
            asyncio.set_event_loop(self._loop)
            try:
                self._server = self._loop.run_until_complete(listen())
                started.append(None)
            except BaseException as exc:   # a busy port: raised in the caller's thread
                started.append(exc)
            ready.set()
            if self._server is not None:
                self._loop.run_forever()

        self._thread = threading.Thread(target=run, name="view-gate", daemon=True)
        self._thread.start()
        ready.wait()
        if started[0] is not None:
            raise started[0]

    @property
    def port(self) -> int:
        assert self._server is not None
        return int(next(iter(self._server.sockets)).getsockname()[1])

    def connected(self) -> int:
        """Clients admitted and not yet gone."""
        with self._lock:
            return len(self._pending) + len(self.clients)

    # -- the handshake ----------------------------------------------------------------------
    async def _admit(self, client: ServerConnection, request: Request) -> Response | None:
        """Refuse over the cap (503), else open the client's upstream connection with the
        subprotocols it offered; an upstream refusal is passed on as it came."""
        if self.connected() >= self.max_clients:
            self.refused += 1
            self.say(f"refused a client from {_peer(client)}: {self.max_clients} clients connected "
                     "(--max-clients)")
            return client.respond(HTTPStatus.SERVICE_UNAVAILABLE,
                                  f"microdubins view: {self.max_clients} clients connected, the most "
                                  "--max-clients allows; try again later\n")
        offered = [p.strip() for v in request.headers.get_all("Sec-WebSocket-Protocol") for p in v.split(",")]
        try:
            upstream = await connect(self.upstream, subprotocols=[p for p in offered if p] or None,  # type: ignore[misc]
                                     compression=None, max_size=None, open_timeout=10)
        except InvalidStatus as exc:
            return client.respond(exc.response.status_code, exc.response.body.decode(errors="replace"))
        except (OSError, asyncio.TimeoutError) as exc:
            return client.respond(HTTPStatus.SERVICE_UNAVAILABLE, f"microdubins view: {exc}\n")
        with self._lock:
            self._pending[client] = upstream
        self._loop.call_later(30.0, self._forget, client)   # a handshake that never completed
        return None

    def _subprotocol(self, client: ServerConnection, offered: Any) -> Any:
        upstream = self._pending.get(client)
        return upstream.subprotocol if upstream is not None else None

    def _forget(self, client: ServerConnection) -> None:
        with self._lock:
            upstream = self._pending.pop(client, None)
        if upstream is not None:
            self._loop.create_task(upstream.close())

    # -- a connected client -----------------------------------------------------------------
    async def _handle(self, client: ServerConnection) -> None:
        with self._lock:
            upstream = self._pending.pop(client, None)
            if upstream is None:
                return
            self._count += 1
            number = self._count
            stats: dict[str, Any] = {"peer": _peer(client), "dropped": 0, "dropped_bytes": 0}
            self.clients[number] = stats
        queue = ClientQueue(self.queue_bytes)
        waiting = asyncio.Event()
        last_sent = [time.monotonic()]
        why = ["left"]

        async def from_server() -> None:
            async for message in upstream:
                if self.server_info is not None and isinstance(message, str) and is_server_info(message):
                    message = json.dumps(self.server_info(json.loads(message)), separators=(",", ":"))
                if queue.put(message) and not stats["dropped"]:
                    self.say(f"client #{number} ({stats['peer']}) is not keeping up: dropping its oldest "
                             f"messages (queue {self.queue_bytes / MIB:g} MiB)")
                stats["dropped"], stats["dropped_bytes"] = queue.dropped, queue.dropped_bytes
                waiting.set()
            why[0] = "the view stopped"

        async def to_client() -> None:
            while True:
                await waiting.wait()
                while queue.items:
                    await client.send(queue.get())
                    last_sent[0] = time.monotonic()
                waiting.clear()

        async def from_client() -> None:
            async for message in client:
                await upstream.send(message)

        async def watch() -> None:
            while True:
                await asyncio.sleep(min(1.0, self.stall_timeout / 4))
                if queue.items and time.monotonic() - last_sent[0] > self.stall_timeout:
                    why[0] = f"stalled: took nothing for {self.stall_timeout:g} s"
                    client.transport.abort()
                    return

        tasks = [asyncio.ensure_future(f()) for f in (from_server, to_client, from_client, watch)]
        try:
            await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
        finally:
            for task in tasks:
                task.cancel()
            await asyncio.gather(*tasks, return_exceptions=True)
            queue.items.clear()
            if why[0].startswith("stalled"):
                client.transport.abort()
            else:
                await _close(client)
            await _close(upstream)
            with self._lock:
                self.clients.pop(number, None)
            if queue.dropped or why[0] != "left":
                self.say(f"client #{number} ({stats['peer']}) disconnected ({why[0]}): {queue.dropped} "
                         f"messages ({queue.dropped_bytes / MIB:.1f} MiB) dropped")

    def close(self) -> None:
        """Stop accepting, drop every client, stop the loop."""
        async def shutdown() -> None:
            if self._server is not None:
                self._server.close()
                for client in list(self._pending):
                    self._forget(client)
                try:
                    await asyncio.wait_for(self._server.wait_closed(), 3.0)
                except asyncio.TimeoutError:
                    pass
        if self._thread.is_alive():
            asyncio.run_coroutine_threadsafe(shutdown(), self._loop).result(timeout=5.0)
            self._loop.call_soon_threadsafe(self._loop.stop)
            self._thread.join(timeout=2.0)


def is_server_info(message: str) -> bool:
    """True for the SDK's serverInfo (its JSON starts with the op; other messages are not parsed)."""
    return message[:40].replace(" ", "").startswith('{"op":"serverInfo"')


async def _close(connection: Any) -> None:
    try:
        await asyncio.wait_for(connection.close(), 2.0)
    except (asyncio.TimeoutError, ConnectionClosed, OSError):
        connection.transport.abort()


def _peer(connection: Any) -> str:
    address = connection.remote_address
    return f"{address[0]}:{address[1]}" if address else "?"
