"""Small helpers the test modules share: free loopback ports, bounded waits, a record with a torn image, a bare
WebSocket client and a Foxglove live-view client built on it."""

from __future__ import annotations

import os
import socket
import threading
import time
from collections.abc import Callable

from flights.common.net import free_port


def free_udp_port() -> int:
    return free_port(socket.SOCK_DGRAM)


def free_tcp_port() -> int:
    return free_port(socket.SOCK_STREAM)


def wait_for(condition: Callable[[], object], timeout_s: float, what: str, poll_s: float = 0.05):
    """Poll ``condition`` until it returns something truthy; fail the test naming ``what`` after ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = condition()
        if value:
            return value
        time.sleep(poll_s)
    raise AssertionError(f"timed out after {timeout_s:.0f} s waiting for {what}")


def stop_process(proc, timeout_s: float = 10.0) -> None:
    """SIGTERM a child (``uavdepth sim`` stops cleanly on it), SIGKILL it if it is still there after ``timeout_s``."""
    import subprocess

    proc.terminate()
    try:
        proc.wait(timeout_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


def tear_image(src, dst, index: int = 2):
    """``src`` rewritten uncompressed with the ``index``-th camera JPEG's headers zeroed: undecodable, as a torn
    write or a bad sector leaves it; every other message intact."""
    from flights.record import RecordReader, RecordWriter

    reader = RecordReader(src)
    plain = str(dst) + ".plain"
    with RecordWriter(plain, block_when_full=True, compression="none") as w:
        for name, values in reader.metadata.items():
            w.write_metadata(name, values)
        for raw in reader.sorted_raw_messages():
            w.log_raw(raw)
    data = bytearray(open(plain, "rb").read())
    starts = [i for i in range(len(data) - 3) if data[i : i + 3] == b"\xff\xd8\xff"]
    s = starts[index]
    data[s + 2 : s + 300] = bytes(298)
    with open(dst, "wb") as f:
        f.write(bytes(data))
    os.unlink(plain)
    return dst


# -- a bare WebSocket client on a raw socket: it can stop reading, which a library client never does ------


def ws_handshake(port: int, protocols=("foxglove.sdk.v1",), origin: str | None = None, timeout: float = 5.0):
    """Open a WebSocket to 127.0.0.1:port; returns (socket, status line + headers, bytes read past them)."""
    import base64

    s = socket.create_connection(("127.0.0.1", port), timeout=timeout)
    head = (f"GET / HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
            f"Sec-WebSocket-Key: {base64.b64encode(os.urandom(16)).decode()}\r\nSec-WebSocket-Version: 13\r\n")  # fmt: skip
    if protocols:
        head += f"Sec-WebSocket-Protocol: {', '.join(protocols)}\r\n"
    if origin:
        head += f"Origin: {origin}\r\n"
    s.sendall((head + "\r\n").encode())
    buf = b""
    while b"\r\n\r\n" not in buf:
        chunk = s.recv(4096)
        if not chunk:
            break
        buf += chunk
    status, _, rest = buf.partition(b"\r\n\r\n")
    return s, status.decode("latin-1"), rest


def ws_send_json(s: socket.socket, obj) -> None:
    """One masked text frame (clients must mask)."""
    import json
    import struct

    data = json.dumps(obj).encode()
    mask = os.urandom(4)
    n = len(data)
    length = bytes([0x80 | n]) if n < 126 else bytes([0x80 | 126]) + struct.pack(">H", n)
    s.sendall(bytes([0x81]) + length + mask + bytes(b ^ mask[i % 4] for i, b in enumerate(data)))


def ws_read_frame(s: socket.socket, buf: bytes = b"") -> tuple[int, bytes, bytes]:
    """(opcode, payload, what was read past it) of the next server frame (servers do not mask)."""
    import struct

    def need(k):
        nonlocal buf
        while len(buf) < k:
            chunk = s.recv(65536)
            if not chunk:
                raise EOFError("the server closed the connection")
            buf += chunk

    need(2)
    op, n, off = buf[0] & 0x0F, buf[1] & 0x7F, 2
    if n == 126:
        need(4)
        n, off = struct.unpack(">H", buf[2:4])[0], 4
    elif n == 127:
        need(10)
        n, off = struct.unpack(">Q", buf[2:10])[0], 10
    need(off + n)
    return op, buf[off : off + n], buf[off + n :]


class LiveViewer(threading.Thread):
    """A Foxglove live-view client: connects once the live view listens on 127.0.0.1:``port``, subscribes to
    every channel it is told of, and counts the messages that arrive on each topic (and keeps each topic's
    last message, :meth:`last`), until the server closes."""

    def __init__(self, port: int):
        super().__init__(daemon=True)
        self.port, self.advertised, self.received, self.error = port, {}, {}, None
        self.channels: dict[str, dict] = {}  # topic -> its advertisement (schema name, encoding, schema)
        self.payloads: dict[str, bytes] = {}  # topic -> the last message's bytes

    def run(self) -> None:
        import json

        try:
            s = None
            deadline = time.monotonic() + 120
            while s is None and time.monotonic() < deadline:
                try:
                    s, head, buf = ws_handshake(self.port)
                except OSError:
                    time.sleep(0.2)
            assert s is not None and head.startswith("HTTP/1.1 101"), "the live view never came up"
            s.settimeout(30)
            subs = {}  # subscription id -> topic
            while True:
                try:
                    op, payload, buf = ws_read_frame(s, buf)
                except (EOFError, OSError):
                    return  # the server closed
                if op == 1:
                    msg = json.loads(payload)
                    unknown = msg.get("op") == "status" and msg.get("message", "").startswith("Unknown channel ID: ")
                    if unknown:  # foxglove-sdk can advertise a new channel an instant before it takes subscriptions
                        cid = int(msg["message"].rsplit(" ", 1)[1])
                        time.sleep(0.1)
                        ws_send_json(s, {"op": "subscribe", "subscriptions": [
                            {"id": sid, "channelId": cid} for sid, t in subs.items() if self.advertised[t] == cid]})  # fmt: skip
                    if msg.get("op") == "advertise":
                        new = [c for c in msg["channels"] if c["topic"] not in self.advertised]
                        for c in new:
                            self.advertised[c["topic"]] = c["id"]
                            self.channels[c["topic"]] = c
                            subs[len(subs) + 1] = c["topic"]
                        wanted = {c["topic"] for c in new}
                        ws_send_json(s, {"op": "subscribe", "subscriptions": [
                            {"id": sid, "channelId": self.advertised[t]} for sid, t in subs.items() if t in wanted]})  # fmt: skip
                elif op == 2 and payload[:1] == b"\x01":  # message data: opcode 1, u32 subscription id, u64 time
                    topic = subs.get(int.from_bytes(payload[1:5], "little"))
                    self.received[topic] = self.received.get(topic, 0) + 1
                    self.payloads[topic] = bytes(payload[13:])
                elif op == 8:
                    return
        except Exception as exc:  # reported by the test, not lost in the thread
            self.error = exc

    def last(self, topic: str):
        """The last message received on ``topic``, decoded by the protobuf schema its advertisement carried."""
        import base64

        from mcap.records import Schema
        from mcap_protobuf.decoder import DecoderFactory

        c = self.channels[topic]
        schema = Schema(id=1, name=c["schemaName"], encoding=c.get("schemaEncoding", "protobuf"),
                        data=base64.b64decode(c["schema"]))  # fmt: skip
        return DecoderFactory().decoder_for(c["encoding"], schema)(self.payloads[topic])
