"""The RTDE variable dictionary: names, types, and where each value lives.

Outputs are read from a cycle's `Snapshot`; inputs are written into `Registers`.
Beyond the variables of PROTOCOLS.md it serves the default recipe of widely used
third-party clients (ur_rtde asks for about sixty), with constant values for what an
emulated arm does not have (currents, temperatures, voltages).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from assistio_sims.ur.registers import BIT_REGISTERS, COUNT, Registers, bit, with_bit
from assistio_sims.ur.snapshot import Snapshot

__all__ = ["INPUTS", "OUTPUTS", "Input", "Output"]


@dataclass(frozen=True)
class Output:
    type: str
    read: Callable[[Snapshot], Any]


@dataclass(frozen=True)
class Input:
    type: str
    write: Callable[[Registers, Any], None]


_ZERO6 = (0.0,) * 6
_ZERO3 = (0.0,) * 3
_GRAVITY = (0.0, 0.0, 9.81)  # tool accelerometer of a flange pointing any way: kept simple


def _const(kind: str, value: Any) -> Output:
    return Output(kind, lambda _s: value)


def _field(kind: str, name: str) -> Output:
    return Output(kind, lambda s: getattr(s, name))


def _outputs() -> dict[str, Output]:
    out: dict[str, Output] = {
        "timestamp": _field("DOUBLE", "timestamp"),
        "actual_q": _field("VECTOR6D", "actual_q"),
        "actual_qd": _field("VECTOR6D", "actual_qd"),
        "target_q": _field("VECTOR6D", "target_q"),
        "target_qd": _field("VECTOR6D", "target_qd"),
        "target_qdd": _field("VECTOR6D", "target_qdd"),
        "actual_TCP_pose": _field("VECTOR6D", "actual_tcp_pose"),
        "actual_TCP_speed": _field("VECTOR6D", "actual_tcp_speed"),
        "actual_TCP_force": _field("VECTOR6D", "actual_tcp_force"),
        "ft_raw_wrench": _field("VECTOR6D", "actual_tcp_force"),
        "target_TCP_pose": _field("VECTOR6D", "target_tcp_pose"),
        "target_TCP_speed": _field("VECTOR6D", "target_tcp_speed"),
        "robot_mode": _field("INT32", "robot_mode"),
        "safety_mode": _field("INT32", "safety_mode"),
        "safety_status": _field("INT32", "safety_mode"),
        "joint_mode": _field("VECTOR6INT32", "joint_mode"),
        "runtime_state": _field("UINT32", "runtime_state"),
        "robot_status_bits": _field("UINT32", "robot_status_bits"),
        "safety_status_bits": _field("UINT32", "safety_status_bits"),
        "speed_scaling": _field("DOUBLE", "speed_scaling"),
        "target_speed_fraction": _field("DOUBLE", "target_speed_fraction"),
        "actual_digital_input_bits": _field("UINT64", "digital_inputs"),
        "actual_digital_output_bits": _field("UINT64", "digital_outputs"),
        "actual_execution_time": _field("DOUBLE", "execution_time"),
        "target_current": _const("VECTOR6D", _ZERO6),
        "target_moment": _const("VECTOR6D", _ZERO6),
        "actual_current": _const("VECTOR6D", _ZERO6),
        "joint_control_output": _const("VECTOR6D", _ZERO6),
        "joint_temperatures": _const("VECTOR6D", (30.0,) * 6),
        "actual_joint_voltage": _const("VECTOR6D", (48.0,) * 6),
        "actual_tool_accelerometer": _const("VECTOR3D", _GRAVITY),
        "actual_momentum": _const("DOUBLE", 0.0),
        "actual_main_voltage": _const("DOUBLE", 48.0),
        "actual_robot_voltage": _const("DOUBLE", 48.0),
        "actual_robot_current": _const("DOUBLE", 0.0),
        "standard_analog_input0": _const("DOUBLE", 0.0),
        "standard_analog_input1": _const("DOUBLE", 0.0),
        "standard_analog_output0": _const("DOUBLE", 0.0),
        "standard_analog_output1": _const("DOUBLE", 0.0),
        "payload": _const("DOUBLE", 0.0),
        "payload_cog": _const("VECTOR3D", _ZERO3),
        "payload_inertia": _const("VECTOR6D", _ZERO6),
        "output_bit_registers0_to_31": Output("UINT32", lambda s: s.registers.output_bits & _LOW),
        "output_bit_registers32_to_63": Output(
            "UINT32", lambda s: s.registers.output_bits >> 32 & _LOW
        ),
        "input_bit_registers0_to_31": Output("UINT32", lambda s: s.registers.input_bits & _LOW),
        "input_bit_registers32_to_63": Output(
            "UINT32", lambda s: s.registers.input_bits >> 32 & _LOW
        ),
    }
    for k in range(COUNT):
        out[f"output_int_register_{k}"] = Output("INT32", _reader("output_int", k))
        out[f"output_double_register_{k}"] = Output("DOUBLE", _reader("output_double", k))
        out[f"input_int_register_{k}"] = Output("INT32", _reader("input_int", k))
        out[f"input_double_register_{k}"] = Output("DOUBLE", _reader("input_double", k))
    for k in BIT_REGISTERS:
        out[f"output_bit_register_{k}"] = Output("BOOL", _bit_reader("output_bits", k))
        out[f"input_bit_register_{k}"] = Output("BOOL", _bit_reader("input_bits", k))
    return out


_LOW = 0xFFFFFFFF


def _reader(bank: str, k: int) -> Callable[[Snapshot], Any]:
    return lambda s: getattr(s.registers, bank)[k]


def _bit_reader(bank: str, k: int) -> Callable[[Snapshot], bool]:
    return lambda s: bit(getattr(s.registers, bank), k)


def _inputs() -> dict[str, Input]:
    def setter(attr: str, cast: Callable[[Any], Any]) -> Callable[[Registers, Any], None]:
        return lambda r, v: setattr(r, attr, cast(v))

    inp: dict[str, Input] = {
        "speed_slider_mask": Input("UINT32", setter("speed_slider_mask", int)),
        "speed_slider_fraction": Input("DOUBLE", setter("speed_slider_fraction", float)),
        "standard_digital_output_mask": Input("UINT8", setter("standard_digital_output_mask", int)),
        "standard_digital_output": Input("UINT8", setter("standard_digital_output", int)),
        "external_force_torque": Input("VECTOR6D", setter("external_force_torque", tuple)),
        "input_bit_registers0_to_31": Input("UINT32", _word_writer(0)),
        "input_bit_registers32_to_63": Input("UINT32", _word_writer(32)),
    }
    for k in range(COUNT):
        inp[f"input_int_register_{k}"] = Input("INT32", _bank_writer("input_int", k))
        inp[f"input_double_register_{k}"] = Input("DOUBLE", _bank_writer("input_double", k))
    for k in BIT_REGISTERS:
        inp[f"input_bit_register_{k}"] = Input("BOOL", _bit_writer(k))
    return inp


def _bank_writer(bank: str, k: int) -> Callable[[Registers, Any], None]:
    def write(r: Registers, v: Any) -> None:
        getattr(r, bank)[k] = v

    return write


def _bit_writer(k: int) -> Callable[[Registers, Any], None]:
    def write(r: Registers, v: Any) -> None:
        r.input_bits = with_bit(r.input_bits, k, bool(v))

    return write


def _word_writer(shift: int) -> Callable[[Registers, Any], None]:
    def write(r: Registers, v: Any) -> None:
        r.input_bits = r.input_bits & ~(_LOW << shift) | (int(v) & _LOW) << shift

    return write


#: Every variable a client may put in an output recipe.
OUTPUTS: dict[str, Output] = _outputs()
#: Every variable a client may put in an input recipe.
INPUTS: dict[str, Input] = _inputs()
