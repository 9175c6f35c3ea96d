"""The stream's transport: ``--to`` addresses in pymavlink's spelling, over plain sockets.

=====================  ==========================================================
``udpout:HOST:PORT``   send datagrams to HOST:PORT (a ground station listening there,
                       QGroundControl and Mission Planner on 14550); replies come back
                       to the stream's own port.  The default, on loopback.
``udpin:HOST:PORT``    listen on HOST:PORT and send to whoever sent the last datagram
                       (the stream starts when the first one arrives)
``tcp:HOST:PORT``      connect to a TCP server
``tcpin:HOST:PORT``    listen and stream to the first client that connects (PX4 SITL
                       connects to its simulator on TCP 4560); the stream starts then
=====================  ==========================================================

Sockets rather than ``mavutil`` connections: the stream needs the socket for ``select``
(waiting for the next packet and for inbound packets at once), datagram boundaries kept (a
malformed datagram must not swallow the next one) and errors it can report per packet.
"""

from __future__ import annotations

import select
import socket
from dataclasses import dataclass

from testbed.errors import InputError

KINDS = ("udpout", "udpin", "tcp", "tcpin")
DEFAULT_TARGET = "udpout:127.0.0.1:14550"


class LinkClosed(Exception):
    """The TCP peer closed the connection."""


@dataclass(frozen=True)
class Target:
    kind: str
    host: str
    port: int

    def __str__(self) -> str:
        return f"{self.kind}:{self.host}:{self.port}"


def parse_target(text: str) -> Target:
    """``KIND:HOST:PORT`` -> Target; InputError naming the problem."""
    allowed = "udpout:HOST:PORT, udpin:HOST:PORT, tcp:HOST:PORT, tcpin:HOST:PORT (e.g. " + DEFAULT_TARGET + ")"
    parts = str(text).split(":")
    if len(parts) != 3 or parts[0] not in KINDS or not parts[1]:
        raise InputError(f"--to: {text!r} is not a MAVLink address (allowed: {allowed})")
    try:
        port = int(parts[2])
    except ValueError:
        raise InputError(f"--to: {text!r}: port {parts[2]!r} is not a number (allowed: {allowed})") from None
    listening = parts[0] in ("udpin", "tcpin")
    if not (0 if listening else 1) <= port <= 65535:
        raise InputError(f"--to: {text!r}: port {port} is out of range (allowed: "
                         f"{'0' if listening else '1'}..65535)")
    return Target(parts[0], parts[1], port)


def _addr(t: Target, kind: int):
    try:
        info = socket.getaddrinfo(t.host, t.port, socket.AF_INET, kind)
    except socket.gaierror as e:
        raise InputError(f"--to: {t}: cannot resolve host {t.host!r}: {e}") from None
    return info[0][4]


class Link:
    """One open transport.  ``send(buf)`` never raises for a datagram that could not go
    (counted in ``send_errors``/``unsent``); ``recv()`` returns the bytes that arrived, one
    item per datagram (UDP) or per read (TCP)."""

    def __init__(self, target: Target):
        self.target = target
        self.datagrams = target.kind.startswith("udp")
        self.peer = None
        self.send_errors = 0
        self.unsent = 0          # packets with no peer to go to yet (udpin)
        self._listen = None
        self._pending: list[bytes] = []
        if target.kind == "udpout":
            self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            self.sock.bind(("0.0.0.0", 0))
            self.peer = _addr(target, socket.SOCK_DGRAM)
        elif target.kind == "udpin":
            self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            self._bind(self.sock, _addr(target, socket.SOCK_DGRAM))
        elif target.kind == "tcp":
            self.sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            self.sock.settimeout(5.0)
            try:
                self.sock.connect(_addr(target, socket.SOCK_STREAM))
            except OSError as e:
                self.sock.close()
                raise InputError(f"--to: {target}: cannot connect: {e}") from None
            self.sock.settimeout(None)
            self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            self.peer = target
        else:
            self._listen = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            self._listen.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            self._bind(self._listen, _addr(target, socket.SOCK_STREAM))
            self._listen.listen(1)
            self.sock = None
        if self.sock is not None:
            self.sock.setblocking(self.datagrams is False)

    @staticmethod
    def _bind(sock, addr):
        try:
            sock.bind(addr)
        except OSError as e:
            sock.close()
            raise InputError(f"--to: cannot listen on {addr[0]}:{addr[1]}: {e}") from None

    @property
    def local_port(self) -> int:
        s = self.sock if self.sock is not None else self._listen
        return s.getsockname()[1]

    @property
    def needs_peer(self) -> bool:
        """True until a listening link has someone to send to."""
        return self.peer is None

    def wait_peer(self, timeout_s: float | None = None) -> bool:
        """Block until a listening link has a peer (udpin: a first datagram, kept for the
        parser via :meth:`recv`; tcpin: a connection).  False on timeout."""
        if not self.needs_peer:
            return True
        waiter = self._listen if self._listen is not None else self.sock
        r, _, _ = select.select([waiter], [], [], timeout_s)
        if not r:
            return False
        if self._listen is not None:
            conn, addr = self._listen.accept()
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            conn.setblocking(True)
            self.sock, self.peer = conn, addr
        else:
            self._pending = self.recv()      # sets the peer; handed on by the next recv()
        return not self.needs_peer

    def fileno(self) -> int:
        return self.sock.fileno() if self.sock is not None else self._listen.fileno()

    def send(self, buf: bytes) -> bool:
        if self.peer is None:
            self.unsent += 1
            return False
        try:
            if self.datagrams:
                self.sock.sendto(buf, self.peer)
            else:
                self.sock.sendall(buf)
            return True
        except (BlockingIOError, InterruptedError):
            self.send_errors += 1
        except OSError as e:
            if not self.datagrams:
                raise LinkClosed(f"{self.target}: {e}") from None
            self.send_errors += 1       # e.g. ENOBUFS; the stream goes on
        return False

    def recv(self) -> list[bytes]:
        """Whatever has arrived (non-blocking)."""
        if self.sock is None:
            return []
        out, self._pending = self._pending, []
        if self.datagrams:
            while True:
                try:
                    data, addr = self.sock.recvfrom(65535)
                except (BlockingIOError, InterruptedError):
                    break
                except OSError:          # ICMP errors reported on the socket: not data
                    continue
                if self.target.kind == "udpin":
                    self.peer = addr
                out.append(data)
            return out
        r, _, _ = select.select([self.sock], [], [], 0)
        if r:
            data = self.sock.recv(65536)
            if not data:
                raise LinkClosed(f"{self.target}: closed by the peer")
            out.append(data)
        return out

    def close(self) -> None:
        for s in (self.sock, self._listen):
            if s is not None:
                s.close()
