"""One RTDE connection: handshake, recipes, start/pause, and the thread that receives the stream.

Requests before `start()` are answered inline, one reply per request. Once the stream
runs, the receive thread owns the socket: it decodes data packages, surfaces text
messages, and hands any other packet (the reply to PAUSE) to the waiting request.
"""

from __future__ import annotations

import contextlib
import logging
import queue
import socket
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from assistio.errors import DeviceFault, DeviceNotFoundError, ProtocolError
from assistio_ur import rtde
from assistio_ur.rtde import ControllerVersion, PacketType, Recipe, TextMessage, Value

__all__ = ["Package", "RTDEClient", "StreamStats"]

log = logging.getLogger(__name__)

_RECV_SIZE = 1 << 16


@dataclass(frozen=True, slots=True)
class Package:
    """One decoded data package and the `time.monotonic()` second it arrived."""

    t: float
    values: tuple[Value, ...]


@dataclass(slots=True)
class StreamStats:
    """What the receive thread counted; gaps come from the controller timestamps."""

    packages: int = 0
    gaps: int = 0
    missing: int = 0
    texts: int = 0


class RTDEClient:
    """A client of the controller's RTDE server (port 30004), protocol version 2."""

    def __init__(self, host: str, port: int, *, timeout: float = 2.0) -> None:
        self.address = f"{host}:{port}"
        self.timeout = timeout
        try:
            self._sock = socket.create_connection((host, port), timeout=timeout)
        except OSError as exc:
            raise DeviceNotFoundError(
                f"UR controller RTDE at {self.address}: {exc}; check the robot is on, "
                "the address, and that RTDE is enabled (Settings > Security > Services)"
            ) from None
        self._sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self._reader = rtde.PacketReader()
        self._send_lock = threading.Lock()
        self._replies: queue.Queue[tuple[PacketType, bytes]] = queue.Queue()
        self._thread: threading.Thread | None = None
        self._closing = False
        self.output: Recipe | None = None
        self.frequency = 0.0
        self.stats = StreamStats()
        self.latest: Package | None = None
        self.messages: list[TextMessage] = []
        #: Why the stream ended (None while it runs or after a deliberate close).
        self.error: BaseException | None = None
        self.arrived = threading.Condition()
        self.on_package: Callable[[Package], None] | None = None
        self.on_text: Callable[[TextMessage], None] | None = None
        self.on_lost: Callable[[BaseException], None] | None = None

    # Requests ------------------------------------------------------------------------------
    def negotiate(self, version: int = rtde.PROTOCOL_VERSION) -> None:
        kind, payload = self._request(
            rtde.request_protocol_version(version), PacketType.REQUEST_PROTOCOL_VERSION
        )
        if not rtde.parse_accepted(kind, payload):
            raise ProtocolError(f"RTDE at {self.address} refused protocol version {version}")

    def controller_version(self) -> ControllerVersion:
        _, payload = self._request(rtde.get_controller_version(), PacketType.GET_URCONTROL_VERSION)
        return rtde.parse_controller_version(payload)

    def setup_outputs(self, names: Sequence[str], frequency: float) -> Recipe:
        _, payload = self._request(rtde.setup_outputs(frequency, names), PacketType.SETUP_OUTPUTS)
        self.output = rtde.parse_recipe(PacketType.SETUP_OUTPUTS, payload, names)
        self.frequency = frequency
        return self.output

    def setup_inputs(self, names: Sequence[str]) -> Recipe:
        _, payload = self._request(rtde.setup_inputs(names), PacketType.SETUP_INPUTS)
        try:
            return rtde.parse_recipe(PacketType.SETUP_INPUTS, payload, names)
        except rtde.RecipeRejected as exc:
            if "IN_USE" in exc.rejected.values():
                raise DeviceFault(
                    f"UR controller at {self.address}: {exc}; another RTDE client (or a "
                    "URCap) owns these registers: stop it first"
                ) from None
            raise

    def start(self) -> None:
        """Start the stream and the receive thread."""
        if self.output is None:
            raise ProtocolError("set up the output recipe before starting RTDE")
        kind, payload = self._request(rtde.encode_packet(PacketType.START), PacketType.START)
        if not rtde.parse_accepted(kind, payload):
            raise DeviceFault(f"UR controller at {self.address} refused to start the stream")
        self._sock.settimeout(self.timeout)
        self._thread = threading.Thread(
            target=self._receive, name=f"assistio-rtde-{self.address}", daemon=True
        )
        self._thread.start()

    def pause(self) -> bool:
        """Stop the stream; the receive thread hands the reply over."""
        kind, payload = self._request(rtde.encode_packet(PacketType.PAUSE), PacketType.PAUSE)
        return rtde.parse_accepted(kind, payload)

    def send(self, recipe: Recipe, values: Sequence[Value]) -> None:
        """Write an input recipe's registers; callable from any thread."""
        self._sendall(recipe.encode(values))

    def close(self) -> None:
        """Close the socket and join the receive thread; idempotent."""
        self._closing = True
        with contextlib.suppress(OSError):
            self._sock.shutdown(socket.SHUT_RDWR)
        self._sock.close()
        thread, self._thread = self._thread, None
        if thread is not None and thread is not threading.current_thread():
            thread.join(timeout=2 * self.timeout)

    @property
    def streaming(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def wait_package(self, timeout: float) -> Package:
        """The next package to arrive; raises DeviceFault when none comes in time."""
        with self.arrived:
            before = self.stats.packages
            self.arrived.wait_for(
                lambda: self.stats.packages > before or self.error is not None, timeout
            )
            if self.stats.packages == before or self.latest is None:
                cause = f" ({self.error})" if self.error else ""
                raise DeviceFault(
                    f"UR controller at {self.address}: no data package within "
                    f"{timeout:.3f} s{cause}"
                )
            return self.latest

    # Internals ------------------------------------------------------------------------------
    def _sendall(self, data: bytes) -> None:
        try:
            with self._send_lock:
                self._sock.sendall(data)
        except OSError as exc:
            raise DeviceFault(f"UR controller at {self.address}: send failed: {exc}") from None

    def _request(self, data: bytes, expect: PacketType) -> tuple[PacketType, bytes]:
        """Send a request and return its reply, skipping text messages on the way."""
        self._sendall(data)
        deadline = time.monotonic() + self.timeout
        while True:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise DeviceFault(f"UR controller at {self.address}: no reply to {expect.name}")
            if self.streaming:
                try:
                    kind, payload = self._replies.get(timeout=remaining)
                except queue.Empty:
                    continue
            else:
                kind, payload = self._next_packet(remaining)
                if kind is PacketType.TEXT_MESSAGE:
                    self._text(rtde.parse_text_message(payload))
                    continue
                if kind is PacketType.DATA_PACKAGE and expect is PacketType.START:
                    continue  # a package sent right after the START reply raced ahead
            if kind is not expect:
                raise ProtocolError(f"expected a {expect.name} reply, got {kind.name}")
            return kind, payload

    def _next_packet(self, timeout: float) -> tuple[PacketType, bytes]:
        self._sock.settimeout(timeout)
        while (packet := self._reader.pop()) is None:
            self._reader.feed(self._recv())
        return packet

    def _recv(self) -> bytes:
        try:
            data = self._sock.recv(_RECV_SIZE)
        except TimeoutError:
            raise DeviceFault(
                f"UR controller at {self.address}: silent for {self.timeout:.1f} s"
            ) from None
        except OSError as exc:
            raise DeviceFault(f"UR controller at {self.address}: {exc}") from None
        if not data:
            raise DeviceFault(f"UR controller at {self.address} closed the connection")
        return data

    def _receive(self) -> None:
        recipe = self.output
        assert recipe is not None
        at = recipe.index("timestamp") if "timestamp" in recipe.names else None
        period = 1.0 / self.frequency
        last_ts: float | None = None
        stats, arrived, reader = self.stats, self.arrived, self._reader
        try:
            while True:
                reader.feed(self._recv())
                now = time.monotonic()
                while (packet := reader.pop()) is not None:
                    kind, payload = packet
                    if kind is PacketType.DATA_PACKAGE:
                        values = recipe.decode(payload)
                        if at is not None:
                            ts = float(values[at])  # type: ignore[arg-type]
                            if last_ts is not None:
                                lost = round((ts - last_ts) / period) - 1
                                if lost > 0:
                                    stats.gaps += 1
                                    stats.missing += lost
                            last_ts = ts
                        package = Package(now, values)
                        with arrived:
                            self.latest = package
                            stats.packages += 1
                            arrived.notify_all()
                        if self.on_package is not None:
                            self.on_package(package)
                    elif kind is PacketType.TEXT_MESSAGE:
                        self._text(rtde.parse_text_message(payload))
                    else:
                        self._replies.put((kind, payload))
        except Exception as exc:
            if self._closing:
                return
            self.error = exc
            with arrived:
                arrived.notify_all()
            if self.on_lost is not None:
                self.on_lost(exc)

    def _text(self, message: TextMessage) -> None:
        self.stats.texts += 1
        self.messages.append(message)
        del self.messages[:-50]
        log.log(logging.ERROR if message.is_error else logging.INFO, "%s", message)
        if self.on_text is not None:
            self.on_text(message)
