"""The RTDE protocol, version 2, as bytes: framing, control messages and data packages.

No sockets here, so the codec is tested and benchmarked on its own. Every packet is a
big-endian `>HB` header (size including the header, type) and a payload. Data packages
are encoded and decoded by a `Recipe`, which compiles one `struct` format for its
fields once, because the stream decodes 500 of them a second.
"""

from __future__ import annotations

import operator
import struct
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from enum import IntEnum
from typing import Any

from assistio.errors import ProtocolError

__all__ = [
    "FIELD_TYPES",
    "HEADER",
    "PROTOCOL_VERSION",
    "ControllerVersion",
    "MessageLevel",
    "PacketReader",
    "PacketType",
    "Recipe",
    "RecipeRejected",
    "TextMessage",
    "Value",
    "encode_packet",
    "get_controller_version",
    "parse_accepted",
    "parse_controller_version",
    "parse_packet",
    "parse_recipe",
    "parse_text_message",
    "request_protocol_version",
    "setup_inputs",
    "setup_outputs",
    "text_message",
]

HEADER = struct.Struct(">HB")
PROTOCOL_VERSION = 2
_MAX_SIZE = 0xFFFF


class PacketType(IntEnum):
    REQUEST_PROTOCOL_VERSION = ord("V")
    GET_URCONTROL_VERSION = ord("v")
    TEXT_MESSAGE = ord("M")
    DATA_PACKAGE = ord("U")
    SETUP_OUTPUTS = ord("O")
    SETUP_INPUTS = ord("I")
    START = ord("S")
    PAUSE = ord("P")


_TYPES = {int(t): t for t in PacketType}

#: RTDE type names and their `struct` codes; vectors are a repeated scalar.
FIELD_TYPES: dict[str, str] = {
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

Value = float | int | bool | tuple[Any, ...]


def _name(kind: int) -> str:
    known = _TYPES.get(kind)
    return f"{known.name} ({chr(kind)!r})" if known else f"type {kind}"


# Framing -------------------------------------------------------------------------------------


def encode_packet(kind: PacketType, payload: bytes = b"") -> bytes:
    """One packet: header and payload."""
    size = HEADER.size + len(payload)
    if size > _MAX_SIZE:
        raise ValueError(f"{_name(kind)} payload of {len(payload)} bytes does not fit a packet")
    return HEADER.pack(size, kind) + payload


def _header(data: bytes | bytearray, offset: int) -> tuple[int, PacketType]:
    """Size and type of the packet at `offset`; a size below the header or a type RTDE
    does not define means the stream is out of step, which no resync can repair."""
    size, kind = HEADER.unpack_from(data, offset)
    known = _TYPES.get(kind)
    if known is None:
        raise ProtocolError(f"unknown RTDE packet type {kind} (size field {size})")
    if size < HEADER.size:
        raise ProtocolError(f"{_name(kind)} packet with size field {size} < {HEADER.size}")
    return size, known


def parse_packet(data: bytes) -> tuple[PacketType, bytes]:
    """Type and payload of exactly one packet; a short or overlong buffer raises."""
    if len(data) < HEADER.size:
        raise ProtocolError(f"truncated RTDE header: {len(data)} of {HEADER.size} bytes")
    size, kind = _header(data, 0)
    if len(data) != size:
        what = "truncated" if len(data) < size else "overlong"
        raise ProtocolError(f"{_name(kind)} packet {what}: {len(data)} bytes, size field {size}")
    return kind, data[HEADER.size :]


class PacketReader:
    """Splits a TCP byte stream into packets, keeping a partial packet for later."""

    def __init__(self) -> None:
        self._buffer = bytearray()

    def feed(self, data: bytes) -> None:
        self._buffer += data

    def pop(self) -> tuple[PacketType, bytes] | None:
        """The next complete packet as (type, payload), or None until more bytes arrive."""
        buffer = self._buffer
        if len(buffer) < HEADER.size:
            return None
        size, kind = _header(buffer, 0)
        if len(buffer) < size:
            return None
        payload = bytes(buffer[HEADER.size : size])
        del buffer[:size]
        return kind, payload

    @property
    def pending(self) -> int:
        """Bytes of an incomplete packet held back."""
        return len(self._buffer)


# Control messages ---------------------------------------------------------------------------

_VERSION_REQUEST = struct.Struct(">H")
_CONTROLLER_VERSION = struct.Struct(">IIII")
_FREQUENCY = struct.Struct(">d")


def request_protocol_version(version: int = PROTOCOL_VERSION) -> bytes:
    return encode_packet(PacketType.REQUEST_PROTOCOL_VERSION, _VERSION_REQUEST.pack(version))


def get_controller_version() -> bytes:
    return encode_packet(PacketType.GET_URCONTROL_VERSION)


def setup_outputs(frequency: float, names: Sequence[str]) -> bytes:
    payload = _FREQUENCY.pack(frequency) + ",".join(names).encode("ascii")
    return encode_packet(PacketType.SETUP_OUTPUTS, payload)


def setup_inputs(names: Sequence[str]) -> bytes:
    return encode_packet(PacketType.SETUP_INPUTS, ",".join(names).encode("ascii"))


def parse_accepted(kind: PacketType, payload: bytes) -> bool:
    """The one-byte success reply of V, S and P."""
    if len(payload) != 1:
        raise ProtocolError(f"{_name(kind)} reply of {len(payload)} bytes, expected 1")
    return payload[0] != 0


@dataclass(frozen=True, slots=True)
class ControllerVersion:
    major: int
    minor: int
    bugfix: int
    build: int

    def __str__(self) -> str:
        return f"{self.major}.{self.minor}.{self.bugfix}.{self.build}"


def parse_controller_version(payload: bytes) -> ControllerVersion:
    if len(payload) != _CONTROLLER_VERSION.size:
        raise ProtocolError(
            f"{_name(PacketType.GET_URCONTROL_VERSION)} reply of {len(payload)} bytes, "
            f"expected {_CONTROLLER_VERSION.size}"
        )
    return ControllerVersion(*_CONTROLLER_VERSION.unpack(payload))


class RecipeRejected(ProtocolError):
    """The controller refused some variables of a recipe (`NOT_FOUND`, `IN_USE`)."""

    def __init__(self, kind: PacketType, rejected: dict[str, str]) -> None:
        self.rejected = rejected
        listed = ", ".join(f"{n} ({why})" for n, why in rejected.items())
        super().__init__(f"{_name(kind)}: controller refused {listed}")


def parse_recipe(kind: PacketType, payload: bytes, names: Sequence[str]) -> Recipe:
    """The reply to SETUP_OUTPUTS / SETUP_INPUTS for the variables asked, as a recipe."""
    if not payload:
        raise ProtocolError(f"{_name(kind)} reply without a recipe id")
    try:
        text = payload[1:].decode("ascii")
    except UnicodeDecodeError:
        raise ProtocolError(f"{_name(kind)} reply with non-ASCII type names") from None
    types = [t.strip() for t in text.split(",")]
    while types and not types[-1]:  # tolerate trailing commas
        types.pop()
    if len(types) != len(names):
        raise ProtocolError(
            f"{_name(kind)} reply has {len(types)} types for {len(names)} variables"
        )
    rejected = {n: t for n, t in zip(names, types, strict=True) if t not in FIELD_TYPES}
    if rejected:
        raise RecipeRejected(kind, rejected)
    return Recipe(payload[0], names, types)


class MessageLevel(IntEnum):
    EXCEPTION = 0
    ERROR = 1
    WARNING = 2
    INFO = 3


@dataclass(frozen=True, slots=True)
class TextMessage:
    """A controller message; `level` stays a plain int when it is not one RTDE defines."""

    message: str
    source: str
    level: int

    @property
    def is_error(self) -> bool:
        return self.level in (MessageLevel.EXCEPTION, MessageLevel.ERROR)

    def __str__(self) -> str:
        level = MessageLevel(self.level).name if self.level in _LEVELS else f"level {self.level}"
        return f"{self.source or 'controller'} {level.lower()}: {self.message}"


_LEVELS = {int(level) for level in MessageLevel}


def text_message(message: str, source: str, level: int) -> bytes:
    """A v2 TEXT_MESSAGE (clients may send them too; the emulated tests use it)."""
    body, origin = message.encode("utf-8"), source.encode("utf-8")
    if len(body) > 255 or len(origin) > 255:
        raise ValueError("message and source are at most 255 bytes each")
    payload = bytes([len(body)]) + body + bytes([len(origin)]) + origin + bytes([level])
    return encode_packet(PacketType.TEXT_MESSAGE, payload)


def parse_text_message(payload: bytes) -> TextMessage:
    """Never raises: a message is information, so one of an unexpected layout is kept whole."""
    if payload:
        n = payload[0]
        end = 1 + n
        if end < len(payload):
            m = payload[end]
            if end + 1 + m + 1 == len(payload):
                return TextMessage(
                    payload[1:end].decode("utf-8", "replace"),
                    payload[end + 1 : end + 1 + m].decode("utf-8", "replace"),
                    payload[-1],
                )
    return TextMessage(payload.decode("utf-8", "replace"), "", MessageLevel.INFO)


# Data packages ------------------------------------------------------------------------------


class Recipe:
    """The fields of one DATA_PACKAGE layout, compiled to a `struct` format once.

    Decoding is one `unpack` and one `itemgetter` that regroups vectors, both in C.
    """

    __slots__ = ("_encode", "_group", "_unpack", "id", "names", "size", "types")

    def __init__(self, recipe_id: int, names: Sequence[str], types: Sequence[str]) -> None:
        if not 0 <= recipe_id <= 0xFF:
            raise ValueError(f"recipe id {recipe_id} is not a uint8")
        if len(names) != len(types) or not names:
            raise ValueError("a recipe needs one type per name, and at least one")
        try:
            codes = [FIELD_TYPES[t] for t in types]
        except KeyError as exc:
            raise ProtocolError(f"unknown RTDE field type {exc.args[0]!r}") from None
        self.id = recipe_id
        self.names = tuple(names)
        self.types = tuple(types)
        fields = "".join(codes)
        pack = struct.Struct(">HBB" + fields)
        self._unpack = struct.Struct(">B" + fields)
        self.size = pack.size
        counts = [int(c[:-1]) if len(c) > 1 else 1 for c in codes]
        self._encode = _compile_encoder(pack, self.id, counts)
        keys: list[int | slice] = []
        at = 1  # after the recipe id
        for n in counts:
            keys.append(at if n == 1 else slice(at, at + n))
            at += n
        self._group: Callable[[tuple[Any, ...]], Any] = operator.itemgetter(*keys)
        if len(keys) == 1:
            single = self._group
            self._group = lambda flat: (single(flat),)

    def index(self, name: str) -> int:
        """Position of a variable in the decoded tuple."""
        try:
            return self.names.index(name)
        except ValueError:
            raise KeyError(f"{name!r} is not in recipe {self.id}") from None

    def encode(self, values: Sequence[Value]) -> bytes:
        """A whole DATA_PACKAGE packet with `values` in recipe order (vectors as sequences)."""
        try:
            return self._encode(values)
        except (ValueError, TypeError, struct.error) as exc:
            raise ValueError(f"recipe {self.id} ({', '.join(self.types)}): {exc}") from None

    def decode(self, payload: bytes) -> tuple[Value, ...]:
        """Field values of a DATA_PACKAGE payload, in recipe order (vectors as tuples)."""
        try:
            flat = self._unpack.unpack(payload)
        except struct.error:
            raise ProtocolError(
                f"{_name(PacketType.DATA_PACKAGE)} of {len(payload)} payload bytes, "
                f"recipe {self.id} needs {self._unpack.size}"
            ) from None
        if flat[0] != self.id:
            raise ProtocolError(
                f"{_name(PacketType.DATA_PACKAGE)} for recipe {flat[0]}, expected {self.id}"
            )
        return self._group(flat)  # type: ignore[no-any-return]


def _compile_encoder(
    pack: struct.Struct, recipe_id: int, counts: Sequence[int]
) -> Callable[[Sequence[Value]], bytes]:
    """One generated function that unpacks the fields, checks vector lengths and packs,
    because a Python loop flattening the vectors would triple the cost of an encode."""
    names = [f"v{i}" for i in range(len(counts))]
    vectors = [(name, n) for name, n in zip(names, counts, strict=True) if n > 1]
    args = ", ".join(f"*{name}" if n > 1 else name for name, n in zip(names, counts, strict=True))
    lines = ["def encode(values):", f"    {', '.join(names)}, = values"]
    if vectors:
        test = " or ".join(f"len({name}) != {n}" for name, n in vectors)
        lines += [f"    if {test}:", "        raise ValueError('a vector of the wrong length')"]
    header = f"{pack.size}, {int(PacketType.DATA_PACKAGE)}, {recipe_id}"
    lines.append(f"    return pack({header}, {args})")
    namespace: dict[str, Any] = {"pack": pack.pack}
    exec("\n".join(lines), namespace)  # the source is built from integers only
    return namespace["encode"]  # type: ignore[no-any-return]
