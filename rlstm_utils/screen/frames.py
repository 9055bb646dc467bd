"""The pipe between the service and its page server: frames of a 4-byte big-endian length and a payload."""
from __future__ import annotations

import struct

FRAME = struct.Struct(">I")


def write_frame(stream, payload: bytes) -> None:
    """One frame on ``stream`` (the service's side of the pipe)."""
    stream.write(FRAME.pack(len(payload)) + payload)
    stream.flush()


def read_frame(stream) -> bytes | None:
    """The next frame of ``stream``; None at its end."""
    head = stream.read(FRAME.size)
    if len(head) < FRAME.size:
        return None
    (n,) = FRAME.unpack(head)
    body = stream.read(n)
    return body if len(body) == n else None


__all__ = ["FRAME", "read_frame", "write_frame"]
