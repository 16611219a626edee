"""The RTDE wire format (protocol version 2), as the controller side reads and writes it.

Every packet is a big-endian `>HB` header (size including the header, type) and a
payload. Written from the protocol facts in PROTOCOLS.md, independently of the driver's
codec, so the two only interoperate if both follow the protocol.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence
from enum import IntEnum
from typing import Any

__all__ = [
    "FIELD_FORMATS",
    "HEADER",
    "MAX_PACKET",
    "PacketType",
    "Recipe",
    "TextLevel",
    "join_names",
    "packet",
    "split_names",
    "text_message",
]

HEADER = struct.Struct(">HB")
MAX_PACKET = 0xFFFF


class PacketType(IntEnum):
    REQUEST_PROTOCOL_VERSION = ord("V")
    GET_URCONTROL_VERSION = ord("v")
    TEXT_MESSAGE = ord("M")
    DATA_PACKAGE = ord("U")
    SETUP_OUTPUTS = ord("O")
    SETUP_INPUTS = ord("I")
    START = ord("S")
    PAUSE = ord("P")


class TextLevel(IntEnum):
    EXCEPTION = 0
    ERROR = 1
    WARNING = 2
    INFO = 3


#: RTDE type name -> struct format of one field.
FIELD_FORMATS: dict[str, str] = {
    "DOUBLE": "d",
    "UINT64": "Q",
    "UINT32": "I",
    "INT32": "i",
    "UINT8": "B",
    "BOOL": "?",
    "VECTOR6D": "6d",
    "VECTOR3D": "3d",
    "VECTOR6INT32": "6i",
    "VECTOR6UINT32": "6I",
}


def packet(kind: int, payload: bytes = b"") -> bytes:
    """One framed packet; raises ValueError when it would not fit the 16-bit size."""
    size = HEADER.size + len(payload)
    if size > MAX_PACKET:
        raise ValueError(f"RTDE packet of {size} bytes exceeds {MAX_PACKET}")
    return HEADER.pack(size, kind) + payload


def _short(text: str) -> bytes:
    data = text.encode("utf-8", "replace")[:255]
    return bytes([len(data)]) + data


def text_message(message: str, source: str, level: TextLevel) -> bytes:
    """A v2 TEXT_MESSAGE: length-prefixed message and source, then the level."""
    return packet(PacketType.TEXT_MESSAGE, _short(message) + _short(source) + bytes([level]))


def split_names(data: bytes) -> list[str]:
    """Comma-joined variable names; trailing commas and surrounding blanks are tolerated."""
    names = [n.strip() for n in data.decode("utf-8", "replace").split(",")]
    while names and not names[-1]:
        names.pop()
    return names


def join_names(names: Sequence[str]) -> bytes:
    return ",".join(names).encode()


class Recipe:
    """The fields of one recipe and the struct that packs a data package of it."""

    def __init__(self, recipe_id: int, names: Sequence[str], types: Sequence[str]) -> None:
        self.id = recipe_id
        self.names = tuple(names)
        self.types = tuple(types)
        formats = [FIELD_FORMATS[t] for t in self.types]
        self._widths = [int(f[:-1]) if len(f) > 1 else 0 for f in formats]
        self.struct = struct.Struct(">B" + "".join(formats))

    @property
    def size(self) -> int:
        """Payload bytes of one data package, recipe id included."""
        return self.struct.size

    def pack(self, values: Sequence[Any]) -> bytes:
        """A DATA_PACKAGE packet; a vector field's value is a sequence of its length."""
        flat: list[Any] = [self.id]
        for width, value in zip(self._widths, values, strict=True):
            if width:
                flat.extend(value)
            else:
                flat.append(value)
        return packet(PacketType.DATA_PACKAGE, self.struct.pack(*flat))

    def unpack(self, payload: bytes) -> list[Any]:
        """Field values of a DATA_PACKAGE payload (recipe id first byte), vectors as tuples."""
        flat = self.struct.unpack(payload)
        out: list[Any] = []
        at = 1
        for width in self._widths:
            if width:
                out.append(flat[at : at + width])
                at += width
            else:
                out.append(flat[at])
                at += 1
        return out
