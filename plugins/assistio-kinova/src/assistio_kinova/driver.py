"""`jaco`: the Kinova Jaco Gen2 (7-DoF, three fingers) as an Arm, through Kinova's SDK.

The SDK is Kinova's closed shared library, loaded with ctypes (sdk.py); in tests and
simulations it is the emulator's C shim with the same functions. Motion is velocity
only: joint velocities (ANGULAR_VELOCITY points, deg/s), the tool twist
(CARTESIAN_VELOCITY points, m/s and rad/s) and the fingers (HandMode VELOCITY_MODE),
re-sent every 10 ms by the driver's own thread (stream.py) for as long as the latest
command is younger than `command_timeout`.
"""

from __future__ import annotations

import contextlib
import os
from dataclasses import dataclass, replace
from typing import Annotated, Any, Protocol, Self, runtime_checkable

import numpy as np
from pydantic import Field, PositiveFloat, model_validator

from assistio import clock
from assistio.arm import Arm, ArmCapabilities, CommandMode
from assistio.errors import ConfigurationError, DeviceFault, DeviceNotFoundError, ProtocolError
from assistio.lifecycle import State
from assistio.messages import ArmCommand, ArmState, GripperCommand, JointCommand, Twist, Vector
from assistio.plugin import PluginConfig
from assistio.sim import SimContext
from assistio_kinova import sdk
from assistio_kinova.api import KinovaAPI
from assistio_kinova.errors import KinovaError
from assistio_kinova.sdk import PositionType
from assistio_kinova.stream import (
    PERIOD,
    StreamStats,
    VelocityStream,
    still,
    velocity_point,
)
from assistio_kinova.units import FingerScale, degrees, radians, values

__all__ = ["ENV_VAR", "Jaco", "JacoConfig", "JacoEmulator", "JacoState"]

#: Path of the SDK library when the configuration names none.
ENV_VAR = "ASSISTIO_KINOVA_SDK"
DOF = 7
#: Finger position when closed, when device.toml [protocol] has no `finger_range`
#: (the Gen2 three-finger hand: 0 open to about 6800 closed).
FINGER_CLOSED = 6800.0
#: MoveHome is done once the joints move less than this, deg/s, for SETTLE_POLLS polls.
_SETTLED_DEG_S = 0.5
_SETTLE_POLLS = 10
_POLL = 0.02
_INSTALL_HINT = (
    "install Kinova's Gen2 SDK (JACO-SDK, from kinovarobotics.com) and set [arm] "
    f'library = "/path/to/{sdk.DEFAULT_LIBRARY}" or the {ENV_VAR} environment variable, '
    "or add the SDK's lib folder to LD_LIBRARY_PATH"
)


@runtime_checkable
class JacoEmulator(Protocol):
    """All the driver needs of the `[sim.NAME]` its `sim` names: the SDK-compatible
    library to load. Nothing else: driver and emulator meet only at the SDK's C API."""

    @property
    def library_path(self) -> str | os.PathLike[str]: ...


class JacoConfig(PluginConfig):
    #: The SDK library (path or name); default: $ASSISTIO_KINOVA_SDK, else the USB layer.
    library: str | None = None
    #: A `[sim.NAME]` Jaco emulator of the same pipeline, whose `library_path` to load.
    sim: str | None = None
    device: str = "kinova-j2s7s300"
    #: The arm to drive when several are connected; default: the first one found.
    serial: str | None = None
    #: Run MoveHome (and wait for it) on every activation.
    home_on_activate: bool = False
    home_timeout: Annotated[float, Field(gt=0.0)] = 30.0
    #: Run InitFingers on activation (the fingers open fully: not while holding something).
    init_fingers: bool = False
    #: Finger position when closed; default: the end of device.toml [protocol] finger_range.
    finger_closed: PositiveFloat | None = None

    @model_validator(mode="after")
    def _one_library(self) -> Self:
        if self.library is not None and self.sim is not None:
            raise ValueError("give either `library` or `sim`, not both")
        return self


@dataclass(frozen=True, slots=True)
class JacoState:
    """Everything the SDK reports, in SI units, read at `t` (`assistio.clock.now()`)."""

    t: float
    q: Vector  # rad
    dq: Vector  # rad/s
    tau: Vector  # N·m (GetAngularForce)
    current: Vector  # A (GetAngularCurrent)
    tool: Vector  # X, Y, Z (m), ThetaX..Z (rad): GetCartesianPosition
    fingers: Vector  # finger units, 0 open
    finger_rates: Vector  # finger units/s, + closes
    gripper: float  # opening, 1 open


class Jaco(Arm):
    """Joint velocity, Cartesian twist and gripper velocity, streamed at 100 Hz."""

    Config = JacoConfig

    def runs_on_simulated_clock(self) -> bool:
        return self.settings.sim is not None  # the emulator, not a real arm

    def __init__(
        self, config: JacoConfig, *, name: str = "arm", sim: SimContext | None = None
    ) -> None:
        super().__init__(config, name=name, sim=sim)
        self.settings = config
        self.library_path: str | None = None
        self.device: sdk.KinovaDevice | None = None
        self._api: KinovaAPI | None = None
        self._initialised = False
        self._stream: VelocityStream | None = None
        self._fingers = FingerScale(config.finger_closed or FINGER_CLOSED)

    @property
    def capabilities(self) -> ArmCapabilities:
        return ArmCapabilities(
            device=self.settings.device,
            dof=DOF,
            modes=frozenset({CommandMode.JOINT_VELOCITY, CommandMode.TWIST, CommandMode.GRIPPER}),
            rate_hz=1.0 / PERIOD,
        )

    @property
    def fingers(self) -> FingerScale:
        return self._fingers

    # Lifecycle -----------------------------------------------------------------------------
    def _on_configure(self) -> None:
        described = self.description.protocol.get("finger_range", [0.0, FINGER_CLOSED])
        self._fingers = FingerScale(float(self.settings.finger_closed or described[1]))
        self._api = KinovaAPI(self._load(self._library_path()), self.name)
        try:
            self._api.call("InitAPI")
            self._initialised = True
            self.device = self._choose(self._api.devices())
            self._api.call("SetActiveDevice", self.device)
            self._read()
        except BaseException:
            self._on_close()
            raise

    def _on_activate(self) -> None:
        api = self._require_api()
        api.call("StartControlAPI")
        try:
            if self.settings.init_fingers:
                api.call("InitFingers")
            if self.settings.home_on_activate:
                self._home(api)
            self._stream = VelocityStream(api, self.name, self.command_timeout)
            self._seed(self._read())
            self._stream.start()
        except BaseException:
            with contextlib.suppress(KinovaError):  # the first error is the one to see
                self._on_deactivate()  # leaves the arm still and the control API released
            raise

    def _on_deactivate(self) -> None:
        """Silence the stream, empty the FIFO, send one still point, release control."""
        stream, self._stream = self._stream, None
        if stream is not None:
            stream.stop()
        api = self._require_api()
        zero = velocity_point(PositionType.ANGULAR_VELOCITY, np.zeros(DOF), 0.0)
        errors = []
        for step in (
            lambda: api.call("EraseAllTrajectories"),
            lambda: api.send(zero),
            lambda: api.call("StopControlAPI"),
        ):
            try:  # every step, even on a faulted arm; the first error is raised after
                step()
            except KinovaError as exc:
                errors.append(exc)
        if errors:
            raise errors[0]

    def _on_close(self) -> None:
        if self._stream is not None:
            self._stream.stop()
            self._stream = None
        api, self._api = self._api, None
        if api is not None and self._initialised:
            self._initialised = False
            api.call("CloseAPI")

    # Arm -----------------------------------------------------------------------------------
    def _read(self) -> ArmState:
        return self._measure()[0]

    def robot_state(self) -> JacoState:
        """The full state, with currents and the tool pose (two more SDK calls than read)."""
        state, fingers, rates = self._measure()
        api = self._require_api()
        assert state.tau is not None and state.gripper is not None
        return JacoState(
            t=state.t,
            q=state.q,
            dq=state.dq,
            tau=state.tau,
            current=values(api.angular("GetAngularCurrent").Actuators),
            tool=values(api.cartesian().Coordinates),
            fingers=fingers,
            finger_rates=rates,
            gripper=state.gripper,
        )

    def _measure(self) -> tuple[ArmState, Vector, Vector]:
        """Angles, velocities and torques as an ArmState; raw finger positions and rates."""
        api = self._require_api()
        t = clock.now()
        position = api.angular("GetAngularPosition")
        velocity = api.angular("GetAngularVelocity")
        force = api.angular("GetAngularForce")
        fingers = values(position.Fingers)
        state = ArmState(
            t,
            radians(values(position.Actuators)),
            radians(values(velocity.Actuators)),
            tau=values(force.Actuators),
            gripper=self._fingers.opening(fingers),
            faults=self._faults(),
        )
        return state, fingers, values(velocity.Fingers)

    def _seed(self, state: ArmState) -> None:
        """Hold still with a fresh command: nothing queued before activation is executed."""
        self._require_api().call("EraseAllTrajectories")
        self._require_stream().hold(still(clock.now()))

    def _write(self, command: ArmCommand) -> ArmCommand:
        stream = self._require_stream()
        held, sent = stream.held, ArmCommand()
        if command.joint is not None:
            if command.joint.mode != "velocity":
                raise ConfigurationError(f"{self.name}: the Jaco takes joint velocities only")
            deg = _float32(degrees(self._clip(command.joint.values)))
            held = replace(
                held, kind=PositionType.ANGULAR_VELOCITY, motion=deg, motion_t=command.joint.t
            )
            sent.joint = JointCommand(command.joint.t, radians(deg))
        elif command.twist is not None:
            twist = _float32(command.twist.values)
            held = replace(
                held, kind=PositionType.CARTESIAN_VELOCITY, motion=twist, motion_t=command.twist.t
            )
            sent.twist = Twist(command.twist.t, twist)
        if command.gripper is not None:
            finger = float(_float32(self._fingers.velocity(command.gripper.velocity)))
            held = replace(held, finger=finger, finger_t=command.gripper.t)
            sent.gripper = GripperCommand(command.gripper.t, self._fingers.opening_rate(finger))
        stream.hold(held)
        return sent

    def _stop(self, command: ArmCommand) -> ArmCommand:
        """Hold still now; a FIFO with motion queued is emptied first."""
        now = clock.now()
        stream = self._require_stream()
        held = stream.held
        if np.any(held.motion) or held.finger:
            self._require_api().call("EraseAllTrajectories")
        stream.hold(still(now))
        return ArmCommand(
            joint=JointCommand(now, np.zeros(DOF)),
            gripper=GripperCommand(now, 0.0),
            stop=True,
            reasons=list(command.reasons),
        )

    def _check(self) -> None:
        """Raise the error that ended the streaming thread, or its unexpected death."""
        stream = self._stream
        if stream is None or self._state is not State.ACTIVE:
            return
        if stream.error is not None:
            raise stream.error
        if not stream.running:
            raise DeviceFault(f"{self.name}: the Jaco streaming thread stopped")

    @property
    def stream_stats(self) -> StreamStats:
        """Points sent, late cycles and expiries of the current activation."""
        return self._stream.stats if self._stream is not None else StreamStats()

    def move_home(self) -> None:
        """MoveHome, waiting until the arm has arrived; the stream pauses meanwhile."""
        self.require_active("move_home")
        stream = self._require_stream()
        stream.pause()
        try:
            self._home(self._require_api())
            self._seed(self._read())
        finally:
            stream.resume()

    # Helpers -------------------------------------------------------------------------------
    def _home(self, api: KinovaAPI) -> None:
        api.call("EraseAllTrajectories")
        api.call("MoveHome")
        deadline = clock.now() + self.settings.home_timeout
        still_polls, last = 0, None
        while still_polls < _SETTLE_POLLS:
            if clock.now() > deadline:
                raise DeviceFault(
                    f"{self.name}: MoveHome did not finish within {self.settings.home_timeout} s"
                )
            clock.sleep(_POLL)
            q = values(api.angular("GetAngularPosition").Actuators)
            dq = values(api.angular("GetAngularVelocity").Actuators)
            moved = last is not None and bool(np.abs(q - last).max() > _SETTLED_DEG_S * _POLL)
            still_polls = 0 if moved or np.abs(dq).max() > _SETTLED_DEG_S else still_polls + 1
            last = q

    def _clip(self, dq: Vector) -> Vector:
        """Joint velocities inside the device's limits, per joint."""
        dq = np.asarray(dq, dtype=float)
        if dq.shape != (DOF,) or not np.isfinite(dq).all():
            raise ValueError(f"{self.name}: expected {DOF} finite joint velocities, got {dq!r}")
        limits = self.description.limits
        if limits is None:
            return dq
        limit = np.asarray(limits.joint_velocity[:DOF], dtype=float)
        return np.clip(dq, -limit, limit)

    def _faults(self) -> tuple[str, ...]:
        """The streaming thread's error, or the fault that put the arm in ERROR."""
        stream = self._stream
        error = stream.error if stream is not None and stream.error is not None else self.error
        return () if error is None else (str(error),)

    def _require_api(self) -> KinovaAPI:
        if self._api is None:
            raise DeviceFault(f"{self.name}: the Kinova SDK is not open (configure first)")
        return self._api

    def _require_stream(self) -> VelocityStream:
        if self._stream is None:
            raise DeviceFault(f"{self.name}: the Jaco is not active")
        return self._stream

    def _library_path(self) -> str:
        """Configuration, then the emulator named by `sim`, then $ASSISTIO_KINOVA_SDK,
        then the SDK's library name for the dynamic loader to search."""
        cfg = self.settings
        if cfg.library is not None:
            return cfg.library
        if cfg.sim is not None:
            return str(self._emulator(cfg.sim).library_path)
        return os.environ.get(ENV_VAR) or sdk.DEFAULT_LIBRARY

    def _emulator(self, name: str) -> JacoEmulator:
        if self.sim is None:
            raise DeviceNotFoundError(f"{self.name}: sim = {name!r}, but no simulators run")
        return self.sim.require(  # type: ignore[type-abstract]
            name, JacoEmulator, wanted_by=f"{self.name} sim",
            what="a Jaco emulator (it has no library_path)",
        )  # fmt: skip

    def _load(self, path: str) -> Any:
        self.library_path = path
        try:
            return sdk.load(path)
        except OSError as exc:
            raise DeviceNotFoundError(
                f"{self.name}: cannot load the Kinova SDK library {path!r} ({exc}); "
                + _INSTALL_HINT
            ) from None
        except AttributeError as exc:
            raise ProtocolError(
                f"{self.name}: {path!r} is not the Kinova Gen2 SDK ({exc})"
            ) from None

    def _choose(self, found: list[sdk.KinovaDevice]) -> sdk.KinovaDevice:
        serials = [_text(d.SerialNumber) for d in found]
        wanted = self.settings.serial
        if not found:
            raise DeviceNotFoundError(
                f"{self.name}: the Kinova SDK finds no arm: is it powered and plugged in, "
                "and may this user open it (Kinova's udev rule)?"
            )
        if wanted is None:
            return found[0]
        if wanted not in serials:
            raise DeviceNotFoundError(
                f"{self.name}: no Kinova arm with serial {wanted!r} (found: {', '.join(serials)})"
            )
        return found[serials.index(wanted)]


def _float32(v: Vector | float) -> Vector:
    """Round to what crosses the C API (float), back as float64."""
    return np.asarray(v, dtype=np.float32).astype(np.float64)


def _text(raw: bytes) -> str:
    return raw.split(b"\0", 1)[0].decode("ascii", "replace").strip()
