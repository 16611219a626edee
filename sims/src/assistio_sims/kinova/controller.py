"""The emulated Jaco controller: the SDK calls' semantics, backed by an arm in a World.

One controller cycle every 10 ms takes one point from a bounded trajectory FIFO, the way
the Gen2 firmware does: a velocity point drives the arm for one cycle only, so a stream
that stops stops the arm one cycle later; position points and time delays stay active
until they are done. Readings come from a snapshot taken each cycle, like the arm's own
status, so a stalled controller shows stale values. SDK calls arrive on the caller's
thread through `call`; one lock orders them with the cycle.
"""

from __future__ import annotations

import math
import threading
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pinocchio as pin

from assistio import clock
from assistio.kinematics import KinematicModel
from assistio_sims.kinova import sdk
from assistio_sims.kinova.sdk import ControlType, HandMode, PositionType, Result
from assistio_sims.world import World, WorldState

__all__ = ["EmulatedJaco", "Identity", "Snapshot", "euler_xyz"]

# Falling further behind than this skips the lost cycles instead of bursting through them.
_MAX_LAG = 0.05
_JOIN_TIMEOUT = 5.0
#: An angular position point is reached within this (degrees).
_REACHED_DEG = 1e-3
#: Synthetic motor model for GetAngularCurrent: the emulated arm has no motors.
_AMPS_PER_NM = 0.1
#: SDK version GetAPIVersion reports (kinova-ros logs "library version: 5.2.0").
API_VERSION = (5, 2, 0)
_ACCEPTED = {
    PositionType.ANGULAR_POSITION,
    PositionType.CARTESIAN_VELOCITY,
    PositionType.ANGULAR_VELOCITY,
    PositionType.TIME_DELAY,
}
# Quantity ids the shim passes to GetAngular / GetCartesian (kinova_emu.c).
_ANGULAR = ("position", "velocity", "force", "current", "command")
_CARTESIAN = ("position", "force", "command")


def euler_xyz(rotation: np.ndarray) -> tuple[float, float, float]:
    """ThetaX, ThetaY, ThetaZ with R = Rx(θx)·Ry(θy)·Rz(θz), Kinova's Euler-XYZ convention."""
    ty = math.asin(float(np.clip(rotation[0, 2], -1.0, 1.0)))
    tx = math.atan2(-rotation[1, 2], rotation[2, 2])
    tz = math.atan2(-rotation[0, 1], rotation[0, 0])
    return tx, ty, tz


@dataclass(frozen=True)
class Identity:
    """What GetDevices reports; strings are at most 19 bytes (SERIAL_LENGTH with NUL)."""

    serial_number: str
    model: str
    version: tuple[int, int, int]
    device_type: int = sdk.DEVICE_TYPE_SPHERICAL_7DOF
    device_id: int = 0


@dataclass(frozen=True, slots=True)
class Snapshot:
    """One cycle's readings in SDK units: degrees, deg/s, N·m, A, metres, rad, finger units.

    `command` is the angular setpoint of the next cycle (deg); `twist_command` the
    Cartesian velocity being executed, if any.
    """

    angles: list[float]
    velocities: list[float]
    torques: list[float]
    currents: list[float]
    command: list[float]
    pose: list[float]
    twist_command: list[float]
    fingers: list[float]
    finger_rates: list[float]
    finger_command: list[float]


@dataclass
class _Point:
    """A parsed trajectory point: SDK units, as sent."""

    kind: PositionType
    delay: float
    cartesian: np.ndarray
    actuators: np.ndarray
    hand: int
    fingers: np.ndarray
    speed_limits: tuple[float, float] | None
    started: float | None = field(default=None)


def _parse(point: sdk.TrajectoryPoint, *, advance: bool) -> _Point | int:
    """The point, or the return code that rejects it; only advanced points carry limits."""
    pos = point.Position
    try:
        kind = PositionType(pos.Type)
    except ValueError:
        return int(Result.ERROR_INVALID_PARAM)
    if kind not in _ACCEPTED:  # Cartesian positions would need the arm's own IK
        return int(Result.ERROR_INVALID_PARAM)
    values = [
        pos.Delay,
        *sdk.cartesian(pos.CartesianPosition),
        *sdk.actuators(pos.Actuators),
        *sdk.fingers(pos.Fingers),
    ]
    if not all(math.isfinite(v) for v in values):
        return int(Result.ERROR_INVALID_PARAM)
    lim = point.Limitations
    return _Point(
        kind=kind,
        delay=float(pos.Delay),
        cartesian=np.array(sdk.cartesian(pos.CartesianPosition)),
        actuators=np.array(sdk.actuators(pos.Actuators)),
        hand=int(pos.HandMode),
        fingers=np.array(sdk.fingers(pos.Fingers)),
        speed_limits=(float(lim.speedParameter1), float(lim.speedParameter2))
        if advance and point.LimitationsActive
        else None,
    )


class EmulatedJaco:
    """The controller and the SDK's call semantics; `call` is the library backend.

    `arm` are the model joints the actuators drive (Actuator1.. in order, at most 7);
    any other joint is held still. Finger positions (0 open .. `finger_max` closed) are
    integrated here and mirrored into the world's gripper opening, since the kinematic
    model locks the finger joints.
    """

    def __init__(
        self,
        world: World,
        model: KinematicModel,
        identity: Identity,
        *,
        arm: Sequence[int],
        home_deg: np.ndarray,
        rate_hz: float = 100.0,
        fifo_size: int = 2000,
        finger_max: float = 6800.0,
        finger_speed: float = 4000.0,
        max_age: float = 0.03,
    ) -> None:
        if not 0 < len(arm) <= sdk.ACTUATORS:
            raise ValueError(f"the SDK drives 1 to {sdk.ACTUATORS} actuators, not {len(arm)}")
        self.world = world
        self.model = model  # the cycle thread's own: pinocchio data is not thread safe
        self.identity = identity
        self.arm = np.array(arm, dtype=int)
        self.home_deg = np.asarray(home_deg, dtype=float)
        self.period = 1.0 / rate_hz
        self.fifo_size = fifo_size
        self.finger_max = finger_max
        self.finger_speed = finger_speed
        self.max_age = max_age
        self._lock = threading.RLock()
        self._fifo: deque[_Point] = deque()
        self._active: _Point | None = None
        self._finger_target: np.ndarray | None = None
        self._fingers = np.full(sdk.FINGERS, (1.0 - world.state().gripper) * finger_max)
        self._finger_rate = np.zeros(sdk.FINGERS)
        self.initialized = False
        self.control = False
        self.control_type = ControlType.CARTESIAN
        self.unplugged = False
        self.fault: int | None = None
        self._stall_until = 0.0
        self.consumed = 0
        self.error: BaseException | None = None
        self._snapshot = self._take(world.state(), np.zeros(model.dof), None)
        self._thread: clock.Thread | None = None
        self._stop = clock.Event()

    # -- the cycle -----------------------------------------------------------------------------

    def tick(self, now: float) -> None:
        """One controller cycle at monotonic time `now`."""
        with self._lock:
            if now < self._stall_until:
                return  # the world's command ages out: the arm stops by itself
            state = self.world.state()
            q = np.array(state.q)
            point = self._current(now)
            dq = np.zeros(self.model.dof)
            twist = None
            self._finger_rate = np.zeros(sdk.FINGERS)
            if point is not None and self.fault is None:
                if point.kind == PositionType.ANGULAR_VELOCITY:
                    dq[self.arm] = np.radians(point.actuators[: self.arm.size])
                elif point.kind == PositionType.CARTESIAN_VELOCITY:
                    twist = point.cartesian
                    dq = self.model.twist_to_joint_velocity(q, twist, self.period)
                elif point.kind == PositionType.ANGULAR_POSITION:
                    dq = self._toward(q, point)
                self._hand(point)
            dq = self._limit(q, dq)
            self._move_fingers(state.gripper)
            self.world.set_joint_velocity(dq, max_age=self.max_age)
            self._snapshot = self._take(state, dq, twist)

    def _current(self, now: float) -> _Point | None:
        """The point this cycle executes: an unfinished one, else the next from the FIFO."""
        active = self._active
        delayed = active is not None and active.kind == PositionType.TIME_DELAY
        if delayed and active.started is not None and now - active.started >= active.delay:
            self._active = active = None
        if active is None and self._fifo:
            active = self._fifo.popleft()
            active.started = now
            self.consumed += 1
            kept = active.kind in (PositionType.ANGULAR_POSITION, PositionType.TIME_DELAY)
            self._active = active if kept else None
        return active

    def _toward(self, q: np.ndarray, point: _Point) -> np.ndarray:
        """Joint velocities that reach an angular position point at the allowed speed."""
        n = self.arm.size
        target = np.radians(point.actuators[:n])
        error = target - q[self.arm]
        speed = self.model.velocity_limit[self.arm].copy()
        if point.speed_limits is not None:  # deg/s: actuators 1-3, then 4-7
            split = np.where(np.arange(n) < 3, *np.radians(point.speed_limits))
            speed = np.minimum(speed, np.maximum(split, 0.0))
        dq = np.zeros(self.model.dof)
        dq[self.arm] = np.clip(error / self.period, -speed, speed)
        done = (np.abs(np.degrees(error)) < _REACHED_DEG) | self._blocked(q, dq)[self.arm]
        if np.all(done | (speed <= 0.0)):
            self._active = None
        return dq

    def _blocked(self, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        return ((q >= self.model.upper) & (dq > 0.0)) | ((q <= self.model.lower) & (dq < 0.0))

    def _limit(self, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        """Actuator speed limits and angular limits: nothing pushes past a joint limit."""
        limit = self.model.velocity_limit
        dq = np.clip(dq, -limit, limit)
        dq[self._blocked(q, dq)] = 0.0
        return dq

    def _hand(self, point: _Point) -> None:
        if point.hand == HandMode.VELOCITY_MODE:
            self._finger_target = None
            self._finger_rate = point.fingers.copy()
        elif point.hand == HandMode.POSITION_MODE:
            self._finger_target = np.clip(point.fingers, 0.0, self.finger_max)

    def _move_fingers(self, gripper: float) -> None:
        """Integrate the fingers within 0..finger_max and mirror them into the gripper."""
        step = self.finger_speed * self.period
        if self._finger_target is not None:  # position mode: land exactly on the target
            error = self._finger_target - self._fingers
            moved = np.where(np.abs(error) <= step, self._finger_target,
                             self._fingers + np.sign(error) * step)  # fmt: skip
            self._finger_rate = (moved - self._fingers) / self.period
            self._fingers = moved
            if np.array_equal(moved, self._finger_target):
                self._finger_target = None
        else:
            rate = np.clip(self._finger_rate, -self.finger_speed, self.finger_speed)
            moved = np.clip(self._fingers + rate * self.period, 0.0, self.finger_max)
            self._finger_rate = (moved - self._fingers) / self.period
            self._fingers = moved
        opening = 1.0 - float(np.mean(self._fingers)) / self.finger_max
        gap = opening - gripper
        self.world.set_gripper_velocity(gap / self.period, max_age=self.max_age)

    def _take(self, state: WorldState, dq: np.ndarray, twist: np.ndarray | None) -> Snapshot:
        model, arm = self.model, self.arm
        q, measured = np.array(state.q), np.array(state.dq)
        gravity = pin.computeGeneralizedGravity(model.model, model.data, q)
        pose = model.forward(q)
        target = self._finger_target
        return Snapshot(
            angles=np.degrees(q[arm]).tolist(),
            velocities=np.degrees(measured[arm]).tolist(),
            torques=gravity[arm].tolist(),
            currents=(np.abs(gravity[arm]) * _AMPS_PER_NM).tolist(),
            command=np.degrees(q[arm] + dq[arm] * self.period).tolist(),
            pose=[*pose.translation.tolist(), *euler_xyz(pose.rotation)],
            twist_command=[] if twist is None else twist.tolist(),
            fingers=self._fingers.tolist(),
            finger_rates=self._finger_rate.tolist(),
            finger_command=(self._fingers if target is None else target).tolist(),
        )

    # -- thread --------------------------------------------------------------------------------

    def start(self) -> None:
        self._stop.clear()
        self._thread = clock.Thread(target=self._run, name="kinova-controller", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        thread, self._thread = self._thread, None
        if thread is not None:
            thread.join(_JOIN_TIMEOUT)
        self.world.set_joint_velocity(np.zeros(self.model.dof))
        self.world.set_gripper_velocity(0.0)

    def check(self) -> None:
        if self.error is not None:
            raise self.error

    def _run(self) -> None:
        ticker = clock.Ticker(self.period, max_lag=_MAX_LAG)
        try:
            while not self._stop.is_set():
                self.tick(clock.now())
                ticker.wait(self._stop)
        except Exception as exc:  # surfaced by check()
            self.error = exc

    # -- fault injection (any thread) ----------------------------------------------------------

    def unplug(self) -> None:
        """The USB cable is out: every call but CloseAPI returns ERROR_NO_DEVICE_FOUND."""
        with self._lock:
            self.unplugged = True

    def replug(self) -> None:
        with self._lock:
            self.unplugged = False

    def stall(self, seconds: float) -> None:
        """Run no controller cycle for `seconds`: the FIFO fills, readings freeze."""
        with self._lock:
            self._stall_until = clock.now() + seconds

    def joint_fault(self, actuator: int) -> None:
        """Actuator `actuator` (1-based) faults: the arm halts, motion commands are NACKed."""
        if not 1 <= actuator <= self.arm.size:
            raise ValueError(f"actuator must be 1..{self.arm.size}, got {actuator}")
        with self._lock:
            self.fault = actuator
            self._erase()

    def clear_fault(self) -> None:
        with self._lock:
            self.fault = None

    @property
    def fifo_count(self) -> int:
        with self._lock:
            return len(self._fifo) + (self._active is not None)

    # -- the SDK calls (the library backend) ---------------------------------------------------

    def call(self, name: str, *args: Any) -> int:
        """Run one SDK call; an exception becomes UNKNOWN_ERROR and is kept for `check`."""
        try:
            with self._lock:
                return int(getattr(self, f"_sdk_{name}")(*args))
        except Exception as exc:
            self.error = exc
            return int(Result.UNKNOWN_ERROR)

    def _gate(self, *, motion: bool = False) -> Result:
        """The code that refuses a call in the current state, or NO_ERROR_KINOVA."""
        if not self.initialized:
            return Result.ERROR_API_NOT_INITIALIZED
        if self.unplugged:
            return Result.ERROR_NO_DEVICE_FOUND
        if motion and self.fault is not None:
            return Result.ERROR_NACK_RECEIVED
        return Result.NO_ERROR_KINOVA

    def _erase(self) -> None:
        self._fifo.clear()
        self._active = None
        self._finger_target = None

    def _sdk_InitAPI(self) -> int:
        if self.unplugged:
            return Result.ERROR_NO_DEVICE_FOUND
        self.initialized = True  # the first device found becomes the active one
        return Result.NO_ERROR_KINOVA

    def _sdk_CloseAPI(self) -> int:
        self.initialized = self.control = False
        self._erase()
        return Result.NO_ERROR_KINOVA

    def _sdk_RefresDevicesList(self) -> int:
        return self._gate()

    def _sdk_StartControlAPI(self) -> int:
        code = self._gate()
        if code == Result.NO_ERROR_KINOVA:
            self.control = True
        return code

    def _sdk_StopControlAPI(self) -> int:
        code = self._gate()
        if code == Result.NO_ERROR_KINOVA:
            self.control = False
            self._erase()
        return code

    def _sdk_SetAngularControl(self) -> int:
        code = self._gate()
        if code == Result.NO_ERROR_KINOVA:
            self.control_type = ControlType.ANGULAR
        return code

    def _sdk_SetCartesianControl(self) -> int:
        code = self._gate()
        if code == Result.NO_ERROR_KINOVA:
            self.control_type = ControlType.CARTESIAN
        return code

    def _sdk_MoveHome(self) -> int:
        code = self._gate(motion=True)
        if code == Result.NO_ERROR_KINOVA:
            self._erase()
            n = self.arm.size
            self._active = _Point(
                kind=PositionType.ANGULAR_POSITION,
                delay=0.0,
                cartesian=np.zeros(6),
                actuators=np.concatenate([self.home_deg[:n], np.zeros(sdk.ACTUATORS - n)]),
                hand=HandMode.HAND_NOMOVEMENT,
                fingers=np.zeros(sdk.FINGERS),
                speed_limits=None,
            )
        return code

    def _sdk_InitFingers(self) -> int:
        code = self._gate(motion=True)
        if code == Result.NO_ERROR_KINOVA:
            self._finger_target = np.zeros(sdk.FINGERS)  # fully open, as after calibration
        return code

    def _sdk_EraseAllTrajectories(self) -> int:
        code = self._gate()
        if code == Result.NO_ERROR_KINOVA:
            self._erase()
        return code

    def _sdk_GetDevices(self, devices: Any, capacity: int, result: Any) -> int:
        code = self._gate()
        result[0] = int(code)
        if code != Result.NO_ERROR_KINOVA or capacity < 1:
            return 0
        ident = self.identity
        device = devices[0]
        device.SerialNumber = ident.serial_number.encode()
        device.Model = ident.model.encode()
        device.VersionMajor, device.VersionMinor, device.VersionRelease = ident.version
        device.DeviceType = ident.device_type
        device.DeviceID = ident.device_id
        return 1

    def _sdk_SetActiveDevice(self, device: Any) -> int:
        code = self._gate()
        if code != Result.NO_ERROR_KINOVA:
            return code
        serial = bytes(device[0].SerialNumber).decode(errors="replace")
        return (
            Result.NO_ERROR_KINOVA
            if serial == self.identity.serial_number
            else Result.ERROR_NO_DEVICE_FOUND
        )

    def _sdk_SendTrajectory(self, point: Any, advance: int) -> int:
        code = self._gate(motion=True)
        if code != Result.NO_ERROR_KINOVA:
            return code
        if not self.control:
            return Result.ERROR_FUNCTION_NOT_ACCESSIBLE
        parsed = _parse(point[0], advance=bool(advance))
        if isinstance(parsed, int):
            return parsed
        if len(self._fifo) + (self._active is not None) >= self.fifo_size:
            return Result.ERROR_OPERATION_INCOMPLETED
        self._fifo.append(parsed)
        return Result.NO_ERROR_KINOVA

    def _sdk_GetGlobalTrajectoryInfo(self, fifo: Any) -> int:
        code = self._gate()
        if code == Result.NO_ERROR_KINOVA:
            count = len(self._fifo) + (self._active is not None)
            fifo[0].TrajectoryCount = count
            fifo[0].UsedPercentage = 100.0 * count / self.fifo_size
            fifo[0].MaxSize = self.fifo_size
        return code

    def _sdk_GetControlType(self, out: Any) -> int:
        code = self._gate()
        if code == Result.NO_ERROR_KINOVA:
            out[0] = int(self.control_type)
        return code

    def _sdk_GetAPIVersion(self, out: Any) -> int:
        for i, part in enumerate(API_VERSION):  # needs no device, like the real library
            out[i] = part
        return Result.NO_ERROR_KINOVA

    def _sdk_GetAngular(self, quantity: int, out: Any) -> int:
        code = self._gate()
        if code != Result.NO_ERROR_KINOVA:
            return code
        if not 0 <= quantity < len(_ANGULAR):
            return Result.ERROR_INVALID_PARAM
        s = self._snapshot
        values, fingers = {
            "position": (s.angles, s.fingers),
            "velocity": (s.velocities, s.finger_rates),
            "force": (s.torques, []),
            "current": (s.currents, []),
            "command": (s.command, s.finger_command),
        }[_ANGULAR[quantity]]
        sdk.fill(out[0].Actuators, values)
        sdk.fill(out[0].Fingers, fingers)
        return code

    def _sdk_GetCartesian(self, quantity: int, out: Any) -> int:
        code = self._gate()
        if code != Result.NO_ERROR_KINOVA:
            return code
        if not 0 <= quantity < len(_CARTESIAN):
            return Result.ERROR_INVALID_PARAM
        s = self._snapshot
        values, fingers = {
            "position": (s.pose, s.fingers),
            "force": ([], []),  # no force sensing in a kinematic world
            "command": (s.twist_command or s.pose, s.finger_command),
        }[_CARTESIAN[quantity]]
        sdk.fill(out[0].Coordinates, values)
        sdk.fill(out[0].Fingers, fingers)
        return code
