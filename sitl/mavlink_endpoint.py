"""The autopilot's MAVLink transports: UDP and TCP endpoints behind one hub.

Like PX4 SITL, a ``udpout://HOST:PORT`` endpoint sends from an ephemeral local port to a
fixed remote (14540 for the offboard API, 14550 for a ground station) and also answers
any other address that talks to that socket; ``udpin://HOST:PORT`` binds and answers every
sender; ``tcpin://HOST:PORT`` accepts several clients; ``tcpout://HOST:PORT`` connects and
reconnects. Bytes only: MAVLink parsing and fault injection live in the autopilot.

Thread contract: :meth:`LinkHub.poll` is called from one I/O thread; :meth:`send` may be
called from any thread (sockets are written under a lock).
"""

from __future__ import annotations

import logging
import selectors
import socket
import threading
import time
from dataclasses import dataclass

from sitl.autopilot_config import parse_link

log = logging.getLogger(__name__)

MAX_UDP_PEERS = 16
TCPOUT_RETRY_S = 1.0


@dataclass(frozen=True, slots=True)
class PeerKey:
    """Who sent a packet: endpoint index plus UDP address or TCP connection number."""

    endpoint: int
    address: tuple[str, int] | None = None
    connection: int = 0


class _Endpoint:
    def __init__(self, index: int, link: str) -> None:
        self.index = index
        self.link = link
        self.scheme, self.host, self.port = parse_link(link)
        self.sock: socket.socket | None = None
        self.peers: list[tuple[str, int]] = []  # UDP peers, oldest first
        self.conns: dict[int, socket.socket] = {}  # TCP connections
        self.next_conn = 1
        self.next_connect_s = 0.0


class LinkHub:
    """All endpoints of one autopilot. Use as a context manager or call :meth:`close`."""

    def __init__(self, links: list[str]) -> None:
        self._endpoints = [_Endpoint(i, link) for i, link in enumerate(links)]
        self._selector = selectors.DefaultSelector()
        self._send_lock = threading.Lock()
        self._closed = False
        try:
            for ep in self._endpoints:
                self._open(ep)
        except OSError:
            self.close()
            raise

    def __enter__(self) -> LinkHub:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _open(self, ep: _Endpoint) -> None:
        if ep.scheme in ("udpout", "udpin"):
            sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            sock.setblocking(False)
            if ep.scheme == "udpin":
                sock.bind((ep.host, ep.port))
            else:
                sock.bind(("0.0.0.0", 0))
                ep.peers.append((socket.gethostbyname(ep.host), ep.port))
            ep.sock = sock
            self._selector.register(sock, selectors.EVENT_READ, (ep, 0))
        elif ep.scheme == "tcpin":
            sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            sock.bind((ep.host, ep.port))
            sock.listen(8)
            sock.setblocking(False)
            ep.sock = sock
            self._selector.register(sock, selectors.EVENT_READ, (ep, -1))

    def bound_ports(self) -> dict[str, int]:
        """Link string -> local port actually bound (udpout: its ephemeral source port)."""
        out = {}
        for ep in self._endpoints:
            if ep.sock is not None:
                out[ep.link] = int(ep.sock.getsockname()[1])
        return out

    def poll(self, timeout_s: float) -> list[tuple[PeerKey, bytes]]:
        """Wait up to ``timeout_s`` for data; returns what arrived, with its sender."""
        if self._closed:
            return []
        self._service_tcpout()
        out: list[tuple[PeerKey, bytes]] = []
        for key, _ in self._selector.select(timeout_s):
            ep, conn_id = key.data
            if conn_id == 0:
                self._read_udp(ep, out)
            elif conn_id == -1:
                self._accept(ep)
            else:
                self._read_tcp(ep, conn_id, key.fileobj, out)
        return out

    def _read_udp(self, ep: _Endpoint, out: list[tuple[PeerKey, bytes]]) -> None:
        sock = ep.sock
        if sock is None:
            return
        for _ in range(64):
            try:
                data, addr = sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                return
            except ConnectionRefusedError:
                continue  # ICMP port unreachable from a peer not listening yet
            addr = (str(addr[0]), int(addr[1]))
            if addr not in ep.peers:
                ep.peers.append(addr)
                if len(ep.peers) > MAX_UDP_PEERS:
                    ep.peers.pop(1 if ep.scheme == "udpout" else 0)
                log.info("%s: new peer %s:%d", ep.link, *addr)
            out.append((PeerKey(ep.index, addr), data))

    def _accept(self, ep: _Endpoint) -> None:
        if ep.sock is None:
            return
        try:
            conn, addr = ep.sock.accept()
        except (BlockingIOError, InterruptedError):
            return
        self._add_conn(ep, conn)
        log.info("%s: client %s:%d connected", ep.link, addr[0], addr[1])

    def _add_conn(self, ep: _Endpoint, conn: socket.socket) -> None:
        conn.setblocking(False)
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        cid = ep.next_conn
        ep.next_conn += 1
        ep.conns[cid] = conn
        self._selector.register(conn, selectors.EVENT_READ, (ep, cid))

    def _read_tcp(self, ep: _Endpoint, cid: int, conn: object,
                  out: list[tuple[PeerKey, bytes]]) -> None:
        if not isinstance(conn, socket.socket):
            return
        try:
            data = conn.recv(65535)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            data = b""
        if not data:
            self._drop_conn(ep, cid)
            return
        out.append((PeerKey(ep.index, None, cid), data))

    def _drop_conn(self, ep: _Endpoint, cid: int) -> None:
        conn = ep.conns.pop(cid, None)
        if conn is None:
            return
        self._selector.unregister(conn)
        conn.close()
        log.info("%s: client %d disconnected", ep.link, cid)

    def _service_tcpout(self) -> None:
        now = time.monotonic()
        for ep in self._endpoints:
            if ep.scheme != "tcpout" or ep.conns or now < ep.next_connect_s:
                continue
            ep.next_connect_s = now + TCPOUT_RETRY_S
            try:
                conn = socket.create_connection((ep.host, ep.port), timeout=0.2)
            except OSError:
                continue
            self._add_conn(ep, conn)

    def send(self, data: bytes, to: PeerKey | None = None) -> int:
        """Send to one peer, or to every peer of every endpoint; returns packets sent."""
        sent = 0
        with self._send_lock:
            if self._closed:
                return 0
            for ep in self._endpoints:
                if to is not None and to.endpoint != ep.index:
                    continue
                sent += self._send_ep(ep, data, to)
        return sent

    def _send_ep(self, ep: _Endpoint, data: bytes, to: PeerKey | None) -> int:
        sent = 0
        if ep.scheme in ("udpout", "udpin"):
            if ep.sock is None:
                return 0
            targets = ep.peers if to is None or to.address is None else [to.address]
            for addr in targets:
                try:
                    ep.sock.sendto(data, addr)
                    sent += 1
                except (BlockingIOError, ConnectionRefusedError):
                    continue
                except OSError as exc:
                    log.debug("%s: send to %s failed: %s", ep.link, addr, exc)
            return sent
        for cid, conn in list(ep.conns.items()):
            if to is not None and to.connection != cid:
                continue
            try:
                conn.sendall(data)
                sent += 1
            except BlockingIOError:
                log.debug("%s: client %d not reading, packet dropped", ep.link, cid)
            except OSError as exc:  # the reader sees the closed connection and drops it
                log.debug("%s: send to client %d failed: %s", ep.link, cid, exc)
        return sent

    def close(self) -> None:
        """Close every socket (idempotent)."""
        with self._send_lock:
            if self._closed:
                return
            self._closed = True
            for ep in self._endpoints:
                for cid in list(ep.conns):
                    self._drop_conn(ep, cid)
                if ep.sock is not None:
                    try:
                        self._selector.unregister(ep.sock)
                    except (KeyError, ValueError):
                        pass
                    ep.sock.close()
            self._selector.close()
