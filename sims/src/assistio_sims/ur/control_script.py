"""The driver's control script, emulated natively instead of interpreting URScript.

The script the driver sends to port 30003 reads a command mode and six values from
input registers every cycle and calls speedj, speedl, servoj or stop; it stops the arm
when the watchdog register stops changing and reports its state in an output register.
The register map and mode numbers come from devices/<arm>/device.toml, which the
driver reads too, so both sides follow one written contract.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from assistio.devices import LimitsSpec
from assistio.kinematics import KinematicModel
from assistio_sims.ur.registers import Registers

__all__ = ["ControlScript", "RegisterMap"]


@dataclass(frozen=True)
class RegisterMap:
    """Register numbers, mode and state values and the watchdog timeout of the script."""

    mode: int
    values: tuple[int, ...]
    acceleration: int
    servo_time: int
    watchdog: int
    state: int
    watchdog_echo: int
    mode_idle: int
    mode_speedj: int
    mode_speedl: int
    mode_servoj: int
    mode_stop: int
    state_stopped: int
    state_running: int
    state_watchdog: int
    watchdog_timeout: float

    @classmethod
    def from_protocol(cls, protocol: Mapping[str, Any]) -> RegisterMap:
        """Read the map from a device description's [protocol] table."""
        values = tuple(int(v) for v in protocol["value_registers"])
        if len(values) != 6:
            raise ValueError(f"value_registers needs 6 registers, got {len(values)}")
        ints = {
            name: int(protocol[key])
            for name, key in (
                ("mode", "mode_register"),
                ("acceleration", "acceleration_register"),
                ("servo_time", "servo_time_register"),
                ("watchdog", "watchdog_register"),
                ("state", "state_register"),
                ("watchdog_echo", "watchdog_echo_register"),
                ("mode_idle", "mode_idle"),
                ("mode_speedj", "mode_speedj"),
                ("mode_speedl", "mode_speedl"),
                ("mode_servoj", "mode_servoj"),
                ("mode_stop", "mode_stop"),
                ("state_stopped", "state_stopped"),
                ("state_running", "state_running"),
                ("state_watchdog", "state_watchdog"),
            )
        }
        return cls(values=values, watchdog_timeout=float(protocol["watchdog_timeout"]), **ints)


def _ramp(current: np.ndarray, target: np.ndarray, max_step: np.ndarray) -> np.ndarray:
    """Move toward `target` by at most `max_step` per component, keeping the direction."""
    delta = target - current
    peak = float(np.max(np.abs(delta) / max_step))
    return target.copy() if peak <= 1.0 else current + delta / peak


def _ramp_norm(current: np.ndarray, target: np.ndarray, max_step: float) -> np.ndarray:
    """Move a 3-vector toward `target` by at most `max_step` in length."""
    delta = target - current
    length = float(np.linalg.norm(delta))
    return target.copy() if length <= max_step else current + delta * (max_step / length)


def _scale_to(v: np.ndarray, limit: np.ndarray) -> np.ndarray:
    """Scale a vector down by one factor so no component exceeds its limit."""
    peak = float(np.max(np.abs(v) / limit))
    return v / peak if peak > 1.0 else v


def _cap_norm(v: np.ndarray, limit: float) -> np.ndarray:
    length = float(np.linalg.norm(v))
    return v * (limit / length) if length > limit else v


class ControlScript:
    """One run of the control script: call `step` once per controller cycle.

    Velocities ramp with the acceleration register (joint rad/s² for speedj and stop,
    tool m/s² and rad/s² for speedl), or with the description's [limits] when it is 0;
    servoj reaches its target in the servo time, within the joint speed limits. The
    watchdog timer starts when the script starts, so a driver that never writes the
    watchdog never moves the arm.
    """

    def __init__(
        self,
        registers: RegisterMap,
        model: KinematicModel,
        limits: LimitsSpec,
        *,
        period: float,
        now: float,
        watchdog_timeout: float | None = None,
    ) -> None:
        self.map = registers
        self.model = model
        self.period = period
        self.watchdog_timeout = (
            registers.watchdog_timeout if watchdog_timeout is None else watchdog_timeout
        )
        self._joint_speed = np.array(limits.joint_velocity, dtype=float)
        self._joint_acc = np.array(limits.joint_acceleration, dtype=float)
        self._linear_speed = limits.cartesian_linear_velocity
        self._angular_speed = limits.cartesian_angular_velocity
        self._linear_acc = limits.cartesian_linear_acceleration
        self._angular_acc = limits.cartesian_angular_acceleration
        self._qd = np.zeros(model.dof)
        self._twist: np.ndarray | None = None
        self._watchdog: int | None = None
        self._watchdog_at = now

    def halt(self) -> None:
        """Forget the current velocity: the arm was stopped from outside the script."""
        self._qd = np.zeros(self.model.dof)
        self._twist = None

    def step(self, reg: Registers, q: np.ndarray, now: float) -> np.ndarray:
        """Joint velocities for this cycle; writes the state and echo output registers."""
        m = self.map
        counter = reg.input_int[m.watchdog]
        if counter != self._watchdog:
            self._watchdog, self._watchdog_at = counter, now
        if now - self._watchdog_at > self.watchdog_timeout:
            reg.output_int[m.state] = m.state_watchdog
            self.halt()
            return self._qd.copy()
        reg.output_int[m.state] = m.state_running
        reg.output_int[m.watchdog_echo] = counter
        mode = reg.input_int[m.mode]
        values = np.array([reg.input_double[k] for k in m.values], dtype=float)
        if not np.all(np.isfinite(values)):
            mode = m.mode_stop
        acc = float(reg.input_double[m.acceleration])
        acc = acc if np.isfinite(acc) and acc > 0.0 else 0.0
        if mode == m.mode_speedl:
            self._qd = self._speedl(q, values, acc)
        else:
            self._twist = None
            if mode == m.mode_speedj:
                self._qd = self._joint_ramp(_scale_to(values, self._joint_speed), acc)
            elif mode == m.mode_servoj:
                self._qd = self._servoj(q, values, float(reg.input_double[m.servo_time]))
            else:  # stop, idle and unknown modes all bring the arm to rest
                self._qd = self._joint_ramp(np.zeros(self.model.dof), acc)
        return self._qd.copy()

    def _joint_ramp(self, target: np.ndarray, acc: float) -> np.ndarray:
        step = (np.full(self.model.dof, acc) if acc else self._joint_acc) * self.period
        return _ramp(self._qd, target, step)

    def _speedl(self, q: np.ndarray, twist: np.ndarray, acc: float) -> np.ndarray:
        target = np.concatenate(
            [_cap_norm(twist[:3], self._linear_speed), _cap_norm(twist[3:], self._angular_speed)]
        )
        current = self._twist if self._twist is not None else self.model.jacobian(q) @ self._qd
        linear = _ramp_norm(current[:3], target[:3], (acc or self._linear_acc) * self.period)
        angular = _ramp_norm(current[3:], target[3:], (acc or self._angular_acc) * self.period)
        self._twist = np.concatenate([linear, angular])
        return self.model.twist_to_joint_velocity(
            q, self._twist, self.period, velocity_limit=self._joint_speed
        )

    def _servoj(self, q: np.ndarray, target: np.ndarray, servo_time: float) -> np.ndarray:
        t = servo_time if np.isfinite(servo_time) and servo_time > self.period else self.period
        return _scale_to((target - q) / t, self._joint_speed)
