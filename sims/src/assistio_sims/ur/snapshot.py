"""One controller cycle's state: what every RTDE output variable is read from."""

from __future__ import annotations

from dataclasses import dataclass

from assistio_sims.ur.registers import Registers

Vector = tuple[float, ...]


@dataclass(frozen=True, slots=True)
class Snapshot:
    """Taken once per cycle, so every client's data package of a cycle agrees."""

    timestamp: float
    actual_q: Vector
    actual_qd: Vector
    target_q: Vector
    target_qd: Vector
    target_qdd: Vector
    actual_tcp_pose: Vector
    actual_tcp_speed: Vector
    actual_tcp_force: Vector
    target_tcp_pose: Vector
    target_tcp_speed: Vector
    robot_mode: int
    safety_mode: int
    joint_mode: tuple[int, ...]
    runtime_state: int
    robot_status_bits: int
    safety_status_bits: int
    speed_scaling: float
    target_speed_fraction: float
    digital_inputs: int
    digital_outputs: int
    execution_time: float
    registers: Registers
