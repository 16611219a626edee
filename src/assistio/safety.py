"""The safety stage: always last in a pipeline, and not removable.

It trusts nothing it did not check. Every message it relies on (the arm state, the
interface sample, each command) must have a finite timestamp that is neither in the future
nor older than its limit, finite values and the shape the arm needs; anything else becomes
a stop, with an event naming the stage that produced it, and never an exception. What
passes is limited: joint and Cartesian velocities and accelerations to the arm's limits
from `devices/`, the tool point to an optional workspace box, impedance to the
description's stiffness, damping, set-point distance and stiffness-rate limits. Every
command leaves stamped with the time of this tick. Stale commands are dropped, never
queued or replayed.

Accelerations are limited against the previous tick's command, which is seeded from the
measured velocity at activation and after every stop, so a command from rest (or from a
motion the arm is still finishing) ramps from what the arm is really doing; and a
previous command the measured velocity lags by more than one `max_command_hold` of
acceleration counts only as far as that lag.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import pinocchio as pin

from assistio.arm import ArmCapabilities, CommandMode
from assistio.config import SafetySection
from assistio.devices import DeviceDescription, ImpedanceLimitsSpec
from assistio.frame import COMMAND_SIGNALS, Frame
from assistio.kinematics import KinematicModel
from assistio.messages import (
    ArmCommand,
    ArmState,
    GripperCommand,
    ImpedanceCommand,
    InterfaceSample,
    JointCommand,
    Twist,
    Vector,
    is_fresh,
)

#: What a stop is for: the `kind` of its `SafetyEvent`.
STOP_KINDS = (
    "no-state", "stale-state", "stale-sample", "stale-command", "bad-timestamp",
    "non-finite", "bad-shape", "bad-command", "tracking-lost",
)  # fmt: skip


@dataclass(frozen=True, slots=True)
class SafetyEvent:
    """Something the safety stage did that the log and the status line should show."""

    t: float
    kind: str  # one of STOP_KINDS
    message: str
    source: str | None = None


@dataclass(frozen=True, slots=True)
class AgeLimits:
    """The oldest (s) a command, an interface sample and an arm state may be and still count."""

    command: float
    sample: float
    state: float


class _Refused(Exception):
    """A check failed: the tick becomes a stop of this kind, blamed on `source`."""

    def __init__(self, kind: str, message: str, source: str | None) -> None:
        super().__init__(message)
        self.kind, self.message, self.source = kind, message, source


_FLOAT = np.dtype(np.float64)


def _finite(values: Vector) -> bool:
    # One C call, cheaper than sum() for short vectors: the dot product is non-finite when
    # any element is (or when the values are absurd, beyond 1e154, which deserves a stop
    # as much).
    return math.isfinite(values.dot(values))


def _scale_to_norm(v: Vector, limit: float) -> Vector:
    """Shrink `v` uniformly so its norm is at most `limit`; direction is kept."""
    norm = float(np.linalg.norm(v))
    return v * (limit / norm) if norm > limit else v


def _scale_to_box(v: Vector, limit: Vector) -> Vector:
    """Shrink `v` uniformly so every |v_i| <= limit_i; direction is kept."""
    ratio = float((np.abs(v) / limit).max()) if v.size else 0.0
    return v / ratio if ratio > 1.0 else v


def _check_time(t: Any, now: float, limit: float, what: str, kind: str,
                source: str | None) -> None:  # fmt: skip
    """Refuse what `is_fresh` refuses, saying why."""
    try:
        t = float(t)
    except (TypeError, ValueError):
        raise _Refused("bad-timestamp", f"{what} from {source} has no timestamp", source) from None
    if is_fresh(t, now, limit):
        return
    if not math.isfinite(t):
        raise _Refused("bad-timestamp", f"{what} from {source} has timestamp {t}", source)
    age = now - t
    if age < 0.0:
        raise _Refused("bad-timestamp",
                       f"{what} from {source} is stamped {-age:.3f} s in the future", source)
    raise _Refused(kind, f"{what} from {source} is {age:.3f} s old (limit {limit:.3f} s)", source)


def _check_vector(values: Any, size: int | None, what: str, source: str | None) -> Vector:
    """`values` as a finite float vector of `size` (any length when None)."""
    if (type(values) is np.ndarray and values.dtype is _FLOAT and values.ndim == 1
            and (size is None or values.shape[0] == size)):  # fmt: skip
        if _finite(values):  # what drivers and filters send: checked without a copy
            return values
        raise _Refused("non-finite", f"non-finite {what} from {source}", source)
    try:
        v = np.asarray(values, dtype=float)
    except (TypeError, ValueError):
        raise _Refused("bad-shape", f"{what} from {source} is not numeric", source) from None
    if v.ndim != 1 or (size is not None and v.shape[0] != size):
        wanted = f"{size} values" if size is not None else "a vector"
        raise _Refused("bad-shape", f"{what} from {source} has shape {v.shape}, not {wanted}",
                       source)  # fmt: skip
    if not _finite(v):
        raise _Refused("non-finite", f"non-finite {what} from {source}", source)
    return v


class SafetyStage:
    """Check, clamp and age-check the command of one tick."""

    def __init__(
        self,
        capabilities: ArmCapabilities,
        description: DeviceDescription,
        kinematics: KinematicModel,
        config: SafetySection,
        *,
        period: float,
        ages: AgeLimits,
    ) -> None:
        """`ages` come from `assistio.pipeline.age_limits`: the configuration's, within the
        arm's hold; `config` gives the velocity and acceleration scales and the workspace."""
        limits = description.limits
        if limits is None:
            raise ValueError(f"device {description.name} has no [limits] table")
        self.capabilities = capabilities
        self.kinematics = kinematics
        self.period = period
        self.ages = ages
        vs, acs = config.velocity_scale, config.acceleration_scale
        self.joint_velocity = np.asarray(limits.joint_velocity, dtype=float) * vs
        self.joint_acceleration = np.asarray(limits.joint_acceleration, dtype=float) * acs
        self.linear_velocity = limits.cartesian_linear_velocity * vs
        self.angular_velocity = limits.cartesian_angular_velocity * vs
        self.linear_acceleration = limits.cartesian_linear_acceleration * acs
        self.angular_acceleration = limits.cartesian_angular_acceleration * acs
        self.impedance: ImpedanceLimitsSpec | None = limits.impedance
        # How far a command may lead the measured velocity (see _accelerate).
        hold = limits.max_command_hold
        self._joint_slack = self.joint_acceleration * hold
        cartesian = np.repeat([self.linear_acceleration, self.angular_acceleration], 3)
        self._twist_slack = cartesian * hold
        self.workspace = (
            (np.asarray(config.workspace.min), np.asarray(config.workspace.max))
            if config.workspace
            else None
        )
        self._dof = capabilities.dof
        self._native_twist = CommandMode.TWIST in capabilities.modes
        self._impedance_spaces = {
            space for space, mode in (("cartesian", CommandMode.CARTESIAN_IMPEDANCE),
                                      ("joint", CommandMode.JOINT_IMPEDANCE))
            if mode in capabilities.modes
        }  # fmt: skip
        self._last_twist = np.zeros(6)
        self._last_joint = np.zeros(self._dof)
        self._last_mode: str | None = None  # "twist" or "joint": which reference is current
        self._stiffness: dict[str, Vector] = {}
        self._seeded = False
        self._last_t: float | None = None
        self._stopped_for: str | None = None

    @property
    def max_command_age(self) -> float:
        return self.ages.command

    @property
    def stopped_for(self) -> str | None:
        """The kind of the stop in force, or None while commands pass."""
        return self._stopped_for

    def reset(self) -> None:
        """Start from what the arm measures: the first command after activation ramps."""
        self._seeded = False
        self._last_t = None
        self._stopped_for = None

    def step(
        self, frame: Frame, now: float, producers: dict[str, str]
    ) -> tuple[ArmCommand, SafetyEvent | None]:
        """The command to send, and an event when a stop starts (not while it lasts)."""
        try:
            state = self._check(frame, now, producers)
            dt = self.period if self._last_t is None else min(max(now - self._last_t, 1e-4), 0.1)
            if not self._seeded:
                self._seed(state)
            command = self._limit(frame, state, now, dt)
        except _Refused as refused:
            return self._stop(now, refused)
        self._last_t = now
        self._stopped_for = None
        return command, None

    def _stop(self, now: float, refused: _Refused) -> tuple[ArmCommand, SafetyEvent | None]:
        self._seeded = False  # the next command ramps from what the arm then measures
        self._last_t = now
        event = None
        if self._stopped_for != refused.kind:
            event = SafetyEvent(now, refused.kind, refused.message, refused.source)
        self._stopped_for = refused.kind
        return ArmCommand.stop_now(now, self._dof, refused.message), event

    # Checks ----------------------------------------------------------------
    def _check(self, frame: Frame, now: float, producers: dict[str, str]) -> ArmState:
        state = frame.state
        arm = producers.get("state", "the arm")
        if state is None:
            raise _Refused("no-state", "no arm state this tick", arm)
        self._check_state(state, now, arm)
        if frame.sample is not None:
            self._check_sample(frame.sample, now, producers.get("sample", "the interface"))
        for signal in COMMAND_SIGNALS:
            part = getattr(frame, signal)
            if part is not None:
                source = producers.get(signal, "an unknown stage")
                _check_time(getattr(part, "t", None), now, self.ages.command, signal,
                            "stale-command", source)  # fmt: skip
                self._check_command(signal, part, source)
        return state

    def _check_state(self, state: ArmState, now: float, arm: str) -> None:
        _check_time(state.t, now, self.ages.state, "arm state", "stale-state", arm)
        _check_vector(state.q, self._dof, "joint positions", arm)
        _check_vector(state.dq, self._dof, "joint velocities", arm)
        if state.tau is not None:
            _check_vector(state.tau, self._dof, "joint torques", arm)
        if state.wrench is not None:
            _check_vector(state.wrench.values, 6, "wrench", arm)
        for name, array in state.sensors.items():
            _check_vector(array.values, len(array.names), f"sensors {name!r}", arm)

    def _check_sample(self, sample: InterfaceSample, now: float, source: str) -> None:
        _check_time(sample.t, now, self.ages.sample, "interface sample", "stale-sample", source)
        _check_vector(sample.channels, None, "interface channels", source)
        tracked = sample.pose
        if tracked is not None:
            if not tracked.valid:
                raise _Refused("tracking-lost", f"{source} lost tracking", source)
            _check_vector(tracked.pose.position, 3, "tracked position", source)
            _check_vector(tracked.pose.orientation, 4, "tracked orientation", source)

    def _check_command(self, signal: str, part: Any, source: str) -> None:
        if isinstance(part, GripperCommand):
            if not math.isfinite(part.velocity):
                raise _Refused("non-finite", f"non-finite gripper from {source}", source)
        elif isinstance(part, Twist):
            _check_vector(part.values, 6, "twist", source)
        elif isinstance(part, JointCommand):
            if part.mode not in ("velocity", "position"):
                raise _Refused("bad-command", f"joint command from {source} has unknown mode "
                               f"{part.mode!r}", source)  # fmt: skip
            _check_vector(part.values, self._dof, f"joint {part.mode}", source)
        elif isinstance(part, ImpedanceCommand):
            self._check_impedance(part, source)
        else:
            raise _Refused("bad-command", f"{signal} from {source} is a "
                           f"{type(part).__name__}", source)  # fmt: skip

    def _check_impedance(self, part: ImpedanceCommand, source: str) -> None:
        if part.space not in ("cartesian", "joint"):
            raise _Refused("bad-command", f"impedance from {source} has unknown space "
                           f"{part.space!r}", source)  # fmt: skip
        size = 6 if part.space == "cartesian" else self._dof
        for attr in ("setpoint", "stiffness", "damping"):
            _check_vector(getattr(part, attr), size, f"impedance {attr}", source)
        limits = self.impedance
        if part.space in self._impedance_spaces and (
            limits is None or not getattr(limits, part.space)
        ):
            raise _Refused("bad-command", f"{part.space} impedance from {source}: the arm's "
                           "description has no limits for it", source)  # fmt: skip

    # Limits ----------------------------------------------------------------
    def _seed(self, state: ArmState) -> None:
        """Take the measured motion as the reference the next command ramps from."""
        dq = np.asarray(state.dq, dtype=float)
        self._last_joint[:] = dq
        self._last_twist[:] = self.kinematics.jacobian(state.q) @ dq
        self._last_mode = None
        self._stiffness.clear()
        self._seeded = True

    def _limit(self, frame: Frame, state: ArmState, now: float, dt: float) -> ArmCommand:
        out = ArmCommand()
        if frame.gripper is not None:
            out.gripper = GripperCommand(now, float(np.clip(frame.gripper.velocity, -1.0, 1.0)))
        if frame.impedance is not None and frame.impedance.space in self._impedance_spaces:
            out.impedance = self._limit_impedance(frame.impedance, state, now, dt)
        if frame.joint is not None:
            self._switch_reference("joint", state)
            if frame.joint.mode == "position":
                out.joint = self._limit_joint_position(frame.joint, state, now, dt)
            else:
                dq = self._limit_joint_velocity(np.asarray(frame.joint.values, float), state, dt)
                out.joint = JointCommand(now, dq)
        elif frame.twist is not None:
            self._switch_reference("twist", state)
            twist = self._limit_twist(np.asarray(frame.twist.values, dtype=float), state, dt)
            if self._native_twist:
                out.twist = Twist(now, twist)
            else:  # both references stay current: the twist's and its joint velocities'
                dq = self.kinematics.twist_to_joint_velocity(
                    state.q, twist, dt, velocity_limit=self.joint_velocity
                )
                out.joint = JointCommand(now, self._limit_joint_velocity(dq, state, dt))
        return out

    def _switch_reference(self, mode: str, state: ArmState) -> None:
        """Carry the current motion over when the command changes space (joint <-> twist)."""
        if self._last_mode == mode:
            return
        if mode == "twist" and self._last_mode == "joint":
            self._last_twist[:] = self.kinematics.jacobian(state.q) @ self._last_joint
        elif mode == "joint" and self._last_mode == "twist" and self._native_twist:
            self._last_joint[:] = state.dq
        self._last_mode = mode

    def _limit_twist(self, twist: Vector, state: ArmState, dt: float) -> Vector:
        v = twist.copy()
        v[:3] = _scale_to_norm(v[:3], self.linear_velocity)
        v[3:] = _scale_to_norm(v[3:], self.angular_velocity)
        prev = self._last_twist
        if self._native_twist:  # with IK, the joint velocities are held to the measured ones
            measured = self.kinematics.jacobian(state.q) @ state.dq
            prev = np.clip(prev, measured - self._twist_slack, measured + self._twist_slack)
        v[:3] = prev[:3] + _scale_to_norm(v[:3] - prev[:3], self.linear_acceleration * dt)
        v[3:] = prev[3:] + _scale_to_norm(v[3:] - prev[3:], self.angular_acceleration * dt)
        if self.workspace is not None:
            position = self.kinematics.forward(state.q).translation
            v[:3] *= self._workspace_scale(position, v[:3], dt)
        self._last_twist[:] = v
        return v

    def _limit_joint_velocity(self, dq: Vector, state: ArmState, dt: float) -> Vector:
        dq = self._accelerate(_scale_to_box(dq, self.joint_velocity), state, dt)
        # Never push a joint further past its position limit.
        kin = self.kinematics
        q_next = state.q + dq * dt
        blocked = ((q_next > kin.upper) & (dq > 0)) | ((q_next < kin.lower) & (dq < 0))
        if blocked.any():
            dq = np.where(blocked, 0.0, dq)
        if self.workspace is not None:
            position = kin.forward(state.q).translation
            linear = kin.jacobian(state.q)[:3] @ dq
            dq = dq * self._workspace_scale(position, linear, dt)
        self._last_joint[:] = dq
        return dq

    def _limit_joint_position(
        self, command: JointCommand, state: ArmState, now: float, dt: float
    ) -> JointCommand:
        """A position target is reached at most at the velocity and acceleration limits."""
        kin = self.kinematics
        target = np.clip(np.asarray(command.values, dtype=float), kin.lower, kin.upper)
        wanted = _scale_to_box((target - state.q) / dt, self.joint_velocity)
        velocity = self._accelerate(wanted, state, dt)
        if self.workspace is not None:
            position = kin.forward(state.q).translation
            linear = kin.jacobian(state.q)[:3] @ velocity
            velocity = velocity * self._workspace_scale(position, linear, dt)
        self._last_joint[:] = velocity
        return JointCommand(now, state.q + velocity * dt, mode="position")

    def _accelerate(self, dq: Vector, state: ArmState, dt: float) -> Vector:
        """`dq` reached from the previous joint velocity within the acceleration limit.

        The previous command counts only as far as the arm could still be following it:
        within what the acceleration limit covers in one `max_command_hold` of the
        measured velocity, so an arm held back (a protective stop, a collision) is never
        asked to jump to a command it stopped following.
        """
        prev = np.clip(self._last_joint, state.dq - self._joint_slack, state.dq + self._joint_slack)
        return prev + _scale_to_box(dq - prev, self.joint_acceleration * dt)

    def _limit_impedance(
        self, command: ImpedanceCommand, state: ArmState, now: float, dt: float
    ) -> ImpedanceCommand:
        """Stiffness and damping into the description's ranges, stiffness at its rate, and
        the set-point within reach of the measured pose."""
        limits = self.impedance
        assert limits is not None  # _check_impedance refused the command otherwise
        space = command.space
        if space == "cartesian":
            k_max = np.asarray(limits.cartesian_stiffness, dtype=float)
            damping = np.asarray(limits.cartesian_damping, dtype=float)
            setpoint = self._near_tool(np.asarray(command.setpoint, dtype=float), state, limits)
        else:
            k_max = np.asarray(limits.joint_stiffness, dtype=float)
            damping = np.asarray(limits.joint_damping, dtype=float)
            reach = limits.joint_setpoint_distance
            assert reach is not None
            setpoint = np.clip(np.asarray(command.setpoint, dtype=float), state.q - reach,
                               state.q + reach)  # fmt: skip
        stiffness = np.clip(np.asarray(command.stiffness, dtype=float), 0.0, k_max)
        previous = self._stiffness.get(space, np.zeros_like(k_max))
        step = limits.stiffness_rate * k_max * dt
        stiffness = previous + np.clip(stiffness - previous, -step, step)
        self._stiffness[space] = stiffness
        return ImpedanceCommand(
            now,
            setpoint,
            stiffness,
            np.clip(np.asarray(command.damping, dtype=float), damping[:, 0], damping[:, 1]),
            space=space,
        )

    def _near_tool(self, setpoint: Vector, state: ArmState, limits: ImpedanceLimitsSpec) -> Vector:
        """A Cartesian set-point [x y z rx ry rz] moved towards the measured tool pose until
        it is within the distance and angle limits."""
        assert limits.setpoint_distance is not None and limits.setpoint_angle is not None
        tool = self.kinematics.forward(state.q)
        out = setpoint.copy()
        out[:3] = tool.translation + _scale_to_norm(setpoint[:3] - tool.translation,
                                                    limits.setpoint_distance)  # fmt: skip
        error = pin.log3(tool.rotation.T @ pin.exp3(setpoint[3:]))
        angle = float(np.linalg.norm(error))
        if angle > limits.setpoint_angle:
            rotation = tool.rotation @ pin.exp3(error * (limits.setpoint_angle / angle))
            out[3:] = pin.log3(rotation)
        return out

    def _workspace_scale(self, position: Vector, linear: Vector, dt: float) -> float:
        """Largest s in [0, 1] so that position + s * linear * dt stays in the box.

        Outside the box, motion further out is refused but motion back in is allowed.
        """
        assert self.workspace is not None
        lo, hi = self.workspace
        scale = 1.0
        for i in range(3):
            step = linear[i] * dt
            if step > 0 and position[i] + step > hi[i]:
                scale = min(scale, max(0.0, (hi[i] - position[i]) / step))
            elif step < 0 and position[i] + step < lo[i]:
                scale = min(scale, max(0.0, (lo[i] - position[i]) / step))
        return scale
