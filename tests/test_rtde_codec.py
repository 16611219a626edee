"""The RTDE codec on hand-made bytes: round trips of every field type, control messages,
and malformed packets, each a ProtocolError naming the packet type."""

from __future__ import annotations

import struct

import pytest

from assistio import devices
from assistio.errors import ProtocolError
from assistio_ur import rtde
from assistio_ur.rtde import PacketType, Recipe
from assistio_ur.script import ScriptProtocol, control_script

SAMPLES: dict[str, rtde.Value] = {
    "DOUBLE": -1.25e-3,
    "UINT64": 2**64 - 1,
    "UINT32": 2**32 - 1,
    "INT32": -(2**31),
    "UINT8": 255,
    "BOOL": True,
    "VECTOR6D": (0.1, -0.2, 0.3, -0.4, 0.5, 3.141592653589793),
    "VECTOR3D": (1.0, 2.5, -9.81),
    "VECTOR6INT32": (-3, -2, -1, 0, 1, 2**31 - 1),
    "VECTOR6UINT32": (0, 1, 2, 3, 4, 2**32 - 1),
}


def _hand_packed(kind: int, payload: bytes) -> bytes:
    return struct.pack(">HB", 3 + len(payload), kind) + payload


@pytest.mark.parametrize("type_name", sorted(SAMPLES))
def test_every_field_type_round_trips_bit_exactly(type_name: str) -> None:
    recipe = Recipe(7, ["x"], [type_name])
    packet = recipe.encode([SAMPLES[type_name]])
    code = rtde.FIELD_TYPES[type_name]
    assert packet == _hand_packed(ord("U"), b"\x07" + struct.pack(">" + code, *_flat(type_name)))
    kind, payload = rtde.parse_packet(packet)
    assert kind is PacketType.DATA_PACKAGE
    assert recipe.decode(payload) == (SAMPLES[type_name],)


def _flat(type_name: str) -> tuple[rtde.Value, ...]:
    value = SAMPLES[type_name]
    return value if isinstance(value, tuple) else (value,)


def test_a_mixed_recipe_keeps_field_order_and_vector_grouping() -> None:
    names = sorted(SAMPLES)
    recipe = Recipe(1, names, names)
    values = tuple(SAMPLES[n] for n in names)
    _, payload = rtde.parse_packet(recipe.encode(values))
    assert recipe.decode(payload) == values
    assert recipe.index("VECTOR3D") == names.index("VECTOR3D")
    assert recipe.size == 3 + 1 + sum(struct.calcsize(">" + rtde.FIELD_TYPES[n]) for n in names)


def test_encode_rejects_wrong_arity_vector_length_and_range() -> None:
    recipe = Recipe(1, ["q", "m"], ["VECTOR6D", "UINT8"])
    with pytest.raises(ValueError, match="expected 2"):
        recipe.encode([(0.0,) * 6])
    with pytest.raises(ValueError, match="wrong length"):
        recipe.encode([(0.0,) * 5, 1])
    with pytest.raises(ValueError):
        recipe.encode([(0.0,) * 6, 256])


def test_control_messages_have_the_documented_layout() -> None:
    assert rtde.request_protocol_version() == b"\x00\x05V\x00\x02"
    assert rtde.get_controller_version() == b"\x00\x03v"
    setup = rtde.setup_outputs(500.0, ["timestamp", "actual_q"])
    assert setup == _hand_packed(ord("O"), struct.pack(">d", 500.0) + b"timestamp,actual_q")
    assert rtde.setup_inputs(["input_int_register_24"]) == _hand_packed(
        ord("I"), b"input_int_register_24"
    )
    assert rtde.encode_packet(PacketType.START) == b"\x00\x03S"
    assert rtde.parse_accepted(PacketType.START, b"\x01") is True
    assert rtde.parse_accepted(PacketType.PAUSE, b"\x00") is False
    version = rtde.parse_controller_version(struct.pack(">IIII", 5, 15, 2, 1234))
    assert (version.major, str(version)) == (5, "5.15.2.1234")


def test_recipe_replies_tolerate_trailing_commas_and_name_refusals() -> None:
    recipe = rtde.parse_recipe(
        PacketType.SETUP_OUTPUTS, b"\x01DOUBLE,VECTOR6D,", ["timestamp", "actual_q"]
    )
    assert (recipe.id, recipe.types) == (1, ("DOUBLE", "VECTOR6D"))
    with pytest.raises(rtde.RecipeRejected) as refused:
        rtde.parse_recipe(PacketType.SETUP_INPUTS, b"\x02INT32,IN_USE", ["a", "b"])
    assert refused.value.rejected == {"b": "IN_USE"}
    assert "SETUP_INPUTS" in str(refused.value)
    with pytest.raises(rtde.RecipeRejected, match="NOT_FOUND"):
        rtde.parse_recipe(PacketType.SETUP_OUTPUTS, b"\x00NOT_FOUND", ["no_such_field"])
    with pytest.raises(ProtocolError, match="2 types for 3"):
        rtde.parse_recipe(PacketType.SETUP_OUTPUTS, b"\x01DOUBLE,DOUBLE", ["a", "b", "c"])


def test_text_messages_decode_and_unknown_ones_are_kept() -> None:
    packet = rtde.text_message("C204A0: protective stop", "Controller", 1)
    kind, payload = rtde.parse_packet(packet)
    message = rtde.parse_text_message(payload)
    assert kind is PacketType.TEXT_MESSAGE and message.is_error
    assert (message.message, message.source) == ("C204A0: protective stop", "Controller")
    odd = rtde.parse_text_message(b"\x02hi\x00\x09")  # a level RTDE does not define
    assert (odd.message, odd.level, odd.is_error) == ("hi", 9, False)
    assert "level 9" in str(odd)
    legacy = rtde.parse_text_message(b"just some text")  # not the v2 layout
    assert legacy.message == "just some text" and not legacy.is_error
    assert rtde.parse_text_message(b"").message == ""


# Malformed packets -----------------------------------------------------------------------

RECIPE = Recipe(3, ["timestamp", "actual_q"], ["DOUBLE", "VECTOR6D"])
GOOD = RECIPE.encode([1.0, (0.0,) * 6])


@pytest.mark.parametrize(
    ("data", "match"),
    [
        (GOOD[:2], "truncated RTDE header"),
        (GOOD[:-1], r"DATA_PACKAGE .*truncated"),
        (GOOD + b"\x00", r"DATA_PACKAGE .*overlong"),
        (b"\x00\x03X", "unknown RTDE packet type 88"),
        (b"\x00\x02U", r"DATA_PACKAGE .*size field 2"),
    ],
    ids=["short-header", "truncated", "overlong", "unknown-type", "size-below-header"],
)
def test_malformed_packets_raise_protocol_error(data: bytes, match: str) -> None:
    with pytest.raises(ProtocolError, match=match):
        rtde.parse_packet(data)


def test_a_wrong_size_field_is_caught_by_the_recipe() -> None:
    shorter = struct.pack(">H", len(GOOD) - 8) + GOOD[2:-8]  # consistent header, short body
    _, payload = rtde.parse_packet(shorter)
    with pytest.raises(ProtocolError, match=r"DATA_PACKAGE .*recipe 3 needs 57"):
        RECIPE.decode(payload)


def test_a_corrupted_recipe_id_is_refused() -> None:
    corrupted = GOOD[:3] + b"\x04" + GOOD[4:]
    _, payload = rtde.parse_packet(corrupted)
    with pytest.raises(ProtocolError, match=r"DATA_PACKAGE .*recipe 4, expected 3"):
        RECIPE.decode(payload)


@pytest.mark.parametrize(
    ("kind", "payload", "match"),
    [
        (PacketType.START, b"", r"START .*0 bytes"),
        (PacketType.REQUEST_PROTOCOL_VERSION, b"\x01\x01", r"REQUEST_PROTOCOL_VERSION .*2 bytes"),
    ],
)
def test_replies_of_the_wrong_size_raise(kind: PacketType, payload: bytes, match: str) -> None:
    with pytest.raises(ProtocolError, match=match):
        rtde.parse_accepted(kind, payload)


def test_other_malformed_replies_raise() -> None:
    with pytest.raises(ProtocolError, match=r"GET_URCONTROL_VERSION .*15 bytes"):
        rtde.parse_controller_version(b"\x00" * 15)
    with pytest.raises(ProtocolError, match=r"SETUP_OUTPUTS .*recipe id"):
        rtde.parse_recipe(PacketType.SETUP_OUTPUTS, b"", ["x"])
    with pytest.raises(ProtocolError, match="unknown RTDE field type"):
        Recipe(1, ["x"], ["VECTOR7D"])


def test_the_reader_splits_a_stream_at_any_byte_boundary() -> None:
    stream = GOOD + rtde.text_message("hello", "test", 3) + GOOD
    for cut in range(1, len(stream)):
        reader = rtde.PacketReader()
        got = []
        for chunk in (stream[:cut], stream[cut:]):
            reader.feed(chunk)
            while (packet := reader.pop()) is not None:
                got.append(packet[0])
        assert got == [PacketType.DATA_PACKAGE, PacketType.TEXT_MESSAGE, PacketType.DATA_PACKAGE]
        assert reader.pending == 0
    reader = rtde.PacketReader()
    reader.feed(b"\x00\x05Z\x00\x00")
    with pytest.raises(ProtocolError, match="unknown RTDE packet type 90"):
        reader.pop()


# The control script ------------------------------------------------------------------------


def test_the_control_script_uses_the_described_registers() -> None:
    description = devices.load("ur5e")
    protocol = ScriptProtocol.from_protocol(description.protocol)
    assert description.limits is not None
    text = control_script(protocol, description.limits)
    for needle in (
        f"read_input_integer_register({protocol.watchdog_register})",
        f"read_input_integer_register({protocol.mode_register})",
        *(f"read_input_float_register({r})" for r in protocol.value_registers),
        f"write_output_integer_register({protocol.state_register}, {protocol.state_watchdog})",
        "speedl(target, a, get_steptime(), a_rot)",
        "speedj(target, a, get_steptime())",
        "servoj(target",
        "stopl(2.5)",
        "stopj(10.0)",
        f"age < {protocol.watchdog_timeout!r}",
    ):
        assert needle in text, needle
    assert text.startswith("def assistio_control():") and text.count("def ") == 1
    assert text.rstrip().endswith("\nend"), "nothing after the program: it would replace it"
    depth = 0
    for line in text.splitlines():
        word = line.strip().split(" ", 1)[0]
        depth += word in ("def", "thread", "while", "if") or -(word == "end")
        assert depth >= 0, line
    assert depth == 0, "every block is closed by an end"
    assert "input_int_register_" in protocol.inputs()[0] and len(protocol.inputs()) == 10
