"""The safety stage: always last in a pipeline, and not removable.

It turns whatever the filters built into a command the arm may execute: non-finite
values and stale commands become a stop, velocities and accelerations are clamped to
the arm's limits from `devices/`, and the tool point is kept inside an optional
workspace box. Stale commands are dropped, never queued or replayed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from assistio.arm import ArmCapabilities, CommandMode
from assistio.config import SafetySection
from assistio.devices import DeviceDescription
from assistio.frame import Frame
from assistio.kinematics import KinematicModel
from assistio.messages import (
    ArmCommand,
    ArmState,
    GripperCommand,
    JointCommand,
    Twist,
    Vector,
)


@dataclass(frozen=True, slots=True)
class SafetyEvent:
    """Something the safety stage did that the log and the status line should show."""

    t: float
    kind: str  # "non-finite" | "stale-command" | "stale-sample" | "no-state"
    message: str
    source: str | None = None


def _finite(values: Vector | None) -> bool:
    # One C call: the sum is non-finite when any element is (or the values are absurd,
    # beyond 1e308, which deserves a stop as much).
    return values is None or math.isfinite(values.sum())


def _scale_to_norm(v: Vector, limit: float) -> Vector:
    """Shrink `v` uniformly so its norm is at most `limit`; direction is kept."""
    norm = float(np.linalg.norm(v))
    return v * (limit / norm) if norm > limit else v


def _scale_to_box(v: Vector, limit: Vector) -> Vector:
    """Shrink `v` uniformly so every |v_i| <= limit_i; direction is kept."""
    ratio = float((np.abs(v) / limit).max()) if v.size else 0.0
    return v / ratio if ratio > 1.0 else v


class SafetyStage:
    """Clamp, validate and age-check the command of one tick."""

    def __init__(
        self,
        capabilities: ArmCapabilities,
        description: DeviceDescription,
        kinematics: KinematicModel,
        config: SafetySection,
        *,
        period: float,
        max_command_age: float,
        max_sample_age: float | None = None,
    ) -> None:
        limits = description.limits
        if limits is None:
            raise ValueError(f"device {description.name} has no [limits] table")
        self.capabilities = capabilities
        self.kinematics = kinematics
        self.period = period
        self.max_command_age = max_command_age
        self.max_sample_age = config.max_sample_age or max_sample_age or max_command_age
        vs, acs = config.velocity_scale, config.acceleration_scale
        self.joint_velocity = np.asarray(limits.joint_velocity, dtype=float) * vs
        self.joint_acceleration = np.asarray(limits.joint_acceleration, dtype=float) * acs
        self.linear_velocity = limits.cartesian_linear_velocity * vs
        self.angular_velocity = limits.cartesian_angular_velocity * vs
        self.linear_acceleration = limits.cartesian_linear_acceleration * acs
        self.angular_acceleration = limits.cartesian_angular_acceleration * acs
        self.workspace = (
            (np.asarray(config.workspace.min), np.asarray(config.workspace.max))
            if config.workspace
            else None
        )
        self._native_twist = CommandMode.TWIST in capabilities.modes
        self._last_twist = np.zeros(6)
        self._last_joint = np.zeros(capabilities.dof)
        self._last_t: float | None = None
        self._stopped_for: str | None = None

    @property
    def stopped_for(self) -> str | None:
        """The kind of the stop in force, or None while commands pass."""
        return self._stopped_for

    def reset(self) -> None:
        """Start from rest: the first command after activation is acceleration-limited."""
        self._last_twist[:] = 0.0
        self._last_joint[:] = 0.0
        self._last_t = None
        self._stopped_for = None

    def step(
        self, frame: Frame, now: float, producers: dict[str, str]
    ) -> tuple[ArmCommand, SafetyEvent | None]:
        """The command to send, and an event when a stop starts (not while it lasts)."""
        reason = self._stop_reason(frame, now, producers)
        if reason is not None:
            kind, message, source = reason
            self._last_twist[:] = 0.0
            self._last_joint[:] = 0.0
            self._last_t = now
            event = None
            if self._stopped_for != kind:
                event = SafetyEvent(now, kind, message, source)
            self._stopped_for = kind
            return ArmCommand.stop_now(now, self.capabilities.dof, message), event
        self._stopped_for = None
        dt = self.period if self._last_t is None else min(max(now - self._last_t, 1e-4), 0.1)
        self._last_t = now
        return self._limit(frame, frame.state, now, dt), None  # type: ignore[arg-type]

    # Checks ----------------------------------------------------------------
    def _stop_reason(
        self, frame: Frame, now: float, producers: dict[str, str]
    ) -> tuple[str, str, str | None] | None:
        if frame.state is None:
            return "no-state", "no arm state this tick", None
        sample = frame.sample
        if sample is not None and now - sample.t > self.max_sample_age:
            age = now - sample.t
            return (
                "stale-sample",
                f"interface sample is {age:.3f} s old (limit {self.max_sample_age:.3f} s)",
                "interface",
            )
        for signal in ("twist", "joint", "impedance", "gripper"):
            part = getattr(frame, signal)
            if part is None:
                continue
            source = producers.get(signal)
            if not self._part_finite(part):
                return "non-finite", f"non-finite {signal} from {source or 'unknown'}", source
            age = now - part.t
            if age > self.max_command_age:
                return (
                    "stale-command",
                    f"{signal} from {source or 'unknown'} is {age:.3f} s old "
                    f"(limit {self.max_command_age:.3f} s)",
                    source,
                )
        return None

    @staticmethod
    def _part_finite(part: object) -> bool:
        if isinstance(part, GripperCommand):
            return math.isfinite(part.velocity)
        return all(
            _finite(getattr(part, attr, None))
            for attr in ("values", "setpoint", "stiffness", "damping")
        )

    # Limits ----------------------------------------------------------------
    def _limit(self, frame: Frame, state: ArmState, now: float, dt: float) -> ArmCommand:
        out = ArmCommand(impedance=frame.impedance)
        if frame.gripper is not None:
            out.gripper = GripperCommand(now, float(np.clip(frame.gripper.velocity, -1.0, 1.0)))
        if frame.joint is not None and frame.joint.mode == "position":
            out.joint = self._limit_joint_position(frame.joint, state, now, dt)
        elif frame.joint is not None:
            out.joint = JointCommand(now, self._limit_joint_velocity(frame.joint.values, state, dt))
        elif frame.twist is not None:
            twist = self._limit_twist(frame.twist.values, state, dt)
            if self._native_twist:
                out.twist = Twist(now, twist)
            else:
                dq = self.kinematics.twist_to_joint_velocity(
                    state.q, twist, dt, velocity_limit=self.joint_velocity
                )
                out.joint = JointCommand(now, self._limit_joint_velocity(dq, state, dt))
        if frame.twist is None or frame.joint is not None:
            self._last_twist[:] = 0.0
        if out.joint is None or out.joint.mode == "position":
            self._last_joint[:] = 0.0
        return out

    def _limit_twist(self, twist: Vector, state: ArmState, dt: float) -> Vector:
        v = np.array(twist, dtype=float)
        v[:3] = _scale_to_norm(v[:3], self.linear_velocity)
        v[3:] = _scale_to_norm(v[3:], self.angular_velocity)
        prev = self._last_twist
        v[:3] = prev[:3] + _scale_to_norm(v[:3] - prev[:3], self.linear_acceleration * dt)
        v[3:] = prev[3:] + _scale_to_norm(v[3:] - prev[3:], self.angular_acceleration * dt)
        if self.workspace is not None:
            position = self.kinematics.forward(state.q).translation
            v[:3] *= self._workspace_scale(position, v[:3], dt)
        self._last_twist[:] = v
        return v

    def _limit_joint_velocity(self, dq: Vector, state: ArmState, dt: float) -> Vector:
        dq = _scale_to_box(np.asarray(dq, dtype=float), self.joint_velocity)
        prev = self._last_joint
        dq = prev + _scale_to_box(dq - prev, self.joint_acceleration * dt)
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
        kin = self.kinematics
        target = np.clip(command.values, kin.lower, kin.upper)
        step = _scale_to_box(target - state.q, self.joint_velocity * dt)
        if self.workspace is not None:
            position = kin.forward(state.q).translation
            linear = kin.jacobian(state.q)[:3] @ (step / dt)
            step = step * self._workspace_scale(position, linear, dt)
        return JointCommand(now, state.q + step, mode="position")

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
