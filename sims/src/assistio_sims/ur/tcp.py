"""A loopback TCP listener with one thread per client, shared by the three ports.

Emulators are test equipment: they only ever bind a loopback address.
"""

from __future__ import annotations

import contextlib
import ipaddress
import socket
import threading
from collections.abc import Callable

__all__ = ["LoopbackServer", "is_loopback", "shutdown"]

_JOIN_TIMEOUT = 5.0


def is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


class LoopbackServer:
    """Accepts clients on `host:port` (0: ephemeral) and runs `handler(conn)` for each.

    A handler ends its client by returning or by an `OSError` (the peer went away); any
    other exception is kept for `check`, and the client is closed either way.
    """

    def __init__(
        self, name: str, host: str, port: int, handler: Callable[[socket.socket], None]
    ) -> None:
        if not is_loopback(host):
            raise ValueError(f"{name}: emulators only listen on loopback, not {host!r}")
        self.name = name
        self._handler = handler
        self._sock = socket.create_server((host, port), family=_family(host))
        self.port: int = self._sock.getsockname()[1]
        self._lock = threading.Lock()
        self._clients: set[socket.socket] = set()
        self._threads: list[threading.Thread] = []
        self._closed = False
        self.error: BaseException | None = None
        self._accept = threading.Thread(target=self._serve, name=f"{name}-accept", daemon=True)

    def start(self) -> None:
        self._accept.start()

    @property
    def client_count(self) -> int:
        with self._lock:
            return len(self._clients)

    def disconnect_all(self) -> None:
        """Close every client connection; the port keeps accepting new ones."""
        with self._lock:
            clients = list(self._clients)
        for conn in clients:
            shutdown(conn)

    def close(self) -> None:
        """Stop accepting, close every client and join the threads; idempotent."""
        with self._lock:
            self._closed = True
        shutdown(self._sock)
        self._sock.close()
        self.disconnect_all()
        if self._accept.is_alive():
            self._accept.join(_JOIN_TIMEOUT)
        for thread in list(self._threads):
            thread.join(_JOIN_TIMEOUT)

    def check(self) -> None:
        if self.error is not None:
            raise self.error

    def _serve(self) -> None:
        while True:
            try:
                conn, _ = self._sock.accept()
            except OSError:
                return
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            with self._lock:
                if self._closed:
                    conn.close()
                    return
                self._clients.add(conn)
                self._threads = [t for t in self._threads if t.is_alive()]
                thread = threading.Thread(
                    target=self._run, args=(conn,), name=f"{self.name}-client", daemon=True
                )
                self._threads.append(thread)
            thread.start()

    def _run(self, conn: socket.socket) -> None:
        try:
            self._handler(conn)
        except OSError:
            pass
        except Exception as exc:  # surfaced by check()
            self.error = exc
        finally:
            with self._lock:
                self._clients.discard(conn)
            shutdown(conn)
            conn.close()


def _family(host: str) -> socket.AddressFamily:
    return socket.AF_INET6 if ":" in host else socket.AF_INET


def shutdown(sock: socket.socket) -> None:
    """Shut both directions, waking a thread blocked in recv; a closed socket is fine."""
    with contextlib.suppress(OSError):
        sock.shutdown(socket.SHUT_RDWR)
