"""The control script: URScript that turns RTDE input registers into motion.

RTDE only writes registers, so a program on the controller must move the arm. This
one runs a thread that copies the registers every control step and times the
watchdog counter the driver changes with each command; the main loop calls `speedl`,
`speedj` or `servoj`, and stops (`stopl` / `stopj`) on the stop or idle mode, or once
the counter has not changed for the watchdog timeout. So the arm stops by itself when
the driver dies, stalls or loses the connection.

Register numbers, mode codes and the timeout are data in devices/ur5e [protocol],
which the controller emulator reads too: the two agree on the wire, not in code.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any

from assistio.devices import LimitsSpec
from assistio.errors import ConfigurationError

__all__ = ["ScriptProtocol", "control_script"]


@dataclass(frozen=True, slots=True)
class ScriptProtocol:
    """The script's registers and codes; field names are the [protocol] keys."""

    mode_register: int  # input int: a mode_* code
    value_registers: tuple[int, ...]  # 6 input doubles: twist, joint speeds or positions
    acceleration_register: int  # input double: of speedl / speedj, 0 = the [limits]
    servo_time_register: int  # input double: servoj t, 0 = one control step
    watchdog_register: int  # input int: changed by the driver with every command
    state_register: int  # output int: a state_* code
    watchdog_echo_register: int  # output int: the watchdog value the script applied
    mode_idle: int
    mode_speedj: int
    mode_speedl: int
    mode_servoj: int
    mode_stop: int
    state_stopped: int
    state_running: int
    state_watchdog: int
    watchdog_timeout: float  # s without a new watchdog value before the script stops

    @classmethod
    def from_protocol(cls, protocol: Mapping[str, Any]) -> ScriptProtocol:
        values: dict[str, Any] = {}
        for f in fields(cls):
            if f.name not in protocol:
                raise ConfigurationError(f"ur5e [protocol]: {f.name} is missing")
            raw = protocol[f.name]
            try:
                if f.name == "value_registers":
                    values[f.name] = tuple(int(r) for r in raw)
                elif f.name == "watchdog_timeout":
                    values[f.name] = float(raw)
                else:
                    values[f.name] = int(raw)
            except (TypeError, ValueError):
                raise ConfigurationError(f"ur5e [protocol]: {f.name}: {raw!r}") from None
        script = cls(**values)
        doubles = [*script.value_registers, script.acceleration_register]
        doubles.append(script.servo_time_register)
        if len(script.value_registers) != 6 or len(set(doubles)) != len(doubles):
            raise ConfigurationError("ur5e [protocol]: need 6 value_registers, no double twice")
        if script.mode_register == script.watchdog_register:
            raise ConfigurationError("ur5e [protocol]: mode_register equals watchdog_register")
        if not script.watchdog_timeout > 0.0:
            raise ConfigurationError("ur5e [protocol]: watchdog_timeout must be positive")
        return script

    def inputs(self) -> list[str]:
        """The input recipe: mode, watchdog, 6 values, acceleration, servo time."""
        return [
            f"input_int_register_{self.mode_register}",
            f"input_int_register_{self.watchdog_register}",
            *(f"input_double_register_{r}" for r in self.value_registers),
            f"input_double_register_{self.acceleration_register}",
            f"input_double_register_{self.servo_time_register}",
        ]

    def outputs(self) -> list[str]:
        """The script's state and watchdog echo, appended to the output recipe."""
        return [
            f"output_int_register_{self.state_register}",
            f"output_int_register_{self.watchdog_echo_register}",
        ]


def control_script(p: ScriptProtocol, limits: LimitsSpec) -> str:
    """The program for port 30003: one top-level `def`, which the controller runs as it
    arrives (a trailing call would be a second program replacing it). The description's
    accelerations stand in for an acceleration register of 0 and decelerate every stop."""
    target = ", ".join(f"read_input_float_register({r})" for r in p.value_registers)
    lin = repr(float(limits.cartesian_linear_acceleration))
    rot = repr(float(limits.cartesian_angular_acceleration))
    joint = repr(float(max(limits.joint_acceleration)))
    return f"""def assistio_control():
  # assistio: motion from RTDE input registers, stopped by a watchdog.
  global mode = {p.mode_idle}
  global target = [0, 0, 0, 0, 0, 0]
  global accel = 0.0
  global servo_time = 0.0
  global fresh = False
  write_output_integer_register({p.state_register}, {p.state_running})

  thread registers():
    last = read_input_integer_register({p.watchdog_register})
    age = {p.watchdog_timeout!r}
    while True:
      beat = read_input_integer_register({p.watchdog_register})
      if beat != last:
        last = beat
        age = 0.0
      else:
        age = age + get_steptime()
      end
      global mode = read_input_integer_register({p.mode_register})
      global target = [{target}]
      global accel = read_input_float_register({p.acceleration_register})
      global servo_time = read_input_float_register({p.servo_time_register})
      global fresh = age < {p.watchdog_timeout!r}
      write_output_integer_register({p.watchdog_echo_register}, last)
      sync()
    end
  end
  reader = run registers()

  moving = {p.mode_idle}
  while True:
    if fresh and mode == {p.mode_speedl}:
      moving = mode
      write_output_integer_register({p.state_register}, {p.state_running})
      a = accel
      a_rot = accel
      if a <= 0:
        a = {lin}
        a_rot = {rot}
      end
      speedl(target, a, get_steptime(), a_rot)
    elif fresh and mode == {p.mode_speedj}:
      moving = mode
      write_output_integer_register({p.state_register}, {p.state_running})
      a = accel
      if a <= 0:
        a = {joint}
      end
      speedj(target, a, get_steptime())
    elif fresh and mode == {p.mode_servoj}:
      moving = mode
      write_output_integer_register({p.state_register}, {p.state_running})
      t = servo_time
      if t <= 0:
        t = get_steptime()
      end
      servoj(target, t=t, lookahead_time=0.1, gain=300)
    else:
      if moving == {p.mode_speedl}:
        stopl({lin})
      elif moving != {p.mode_idle}:
        stopj({joint})
      end
      moving = {p.mode_idle}
      if fresh:
        write_output_integer_register({p.state_register}, {p.state_running})
      else:
        write_output_integer_register({p.state_register}, {p.state_watchdog})
      end
      sync()
    end
  end
end
"""
