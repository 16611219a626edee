"""`ur5e`: the UR5e as an Arm, over RTDE with a control script and the dashboard server.

The controller streams its state at 500 Hz; the RTDE receive thread keeps the latest
package and watches the safety mode, so `read()` never blocks and a protective stop
reaches `check()` within one package. Commands are register writes that the control
script (script.py) executes with `speedl` / `speedj`; each one bumps the watchdog
register, so the arm stops by itself when commands stop coming.

Reconnect policy: a connection lost while inactive is re-established with backoff;
lost while active it is a DeviceFault, because resuming motion silently is unsafe.
"""

from __future__ import annotations

import contextlib
import socket
import threading
import time
from dataclasses import dataclass
from typing import Annotated, Protocol, runtime_checkable

import numpy as np
from pydantic import Field

from assistio.arm import Arm, ArmCapabilities, CommandMode
from assistio.errors import (
    AssistioError,
    ConfigurationError,
    DeviceFault,
    DeviceNotFoundError,
)
from assistio.lifecycle import State
from assistio.messages import ArmCommand, ArmState, JointCommand, Twist, Vector, Wrench
from assistio.plugin import PluginConfig
from assistio.sim import SimContext
from assistio_ur.client import Package, RTDEClient, StreamStats
from assistio_ur.dashboard import Dashboard
from assistio_ur.faults import RobotMode, RuntimeState, SafetyMode, mode_name, safety_fault
from assistio_ur.rtde import ControllerVersion, Recipe, TextMessage
from assistio_ur.script import ScriptProtocol, control_script

__all__ = ["UR5e", "UR5eConfig", "URControllerEmulator", "URState"]

Port = Annotated[int, Field(ge=0, le=0xFFFF)]
PORT_KEYS = ("rtde_port", "dashboard_port", "script_port")
#: Where actual_TCP_force acts: the tool flange (robot.urdf's tool0), in base coordinates.
TCP_FRAME = "tool0"
#: The state the driver streams; the control script's registers are appended.
OUTPUTS = (
    "timestamp",
    "actual_q",
    "actual_qd",
    "actual_TCP_pose",
    "actual_TCP_force",
    "robot_mode",
    "safety_mode",
    "runtime_state",
    "speed_scaling",
)
_MIN_CONTROLLER_MAJOR = 5  # e-Series; CB3 (3.x) streams at 125 Hz at most


@runtime_checkable
class URControllerEmulator(Protocol):
    """All the driver needs of the `[sim.NAME]` its `sim` names: the ports it listens on
    (`PORT_KEYS`), once started. Nothing else: driver and emulator meet only on the wire."""

    rtde_port: int
    dashboard_port: int
    script_port: int


class UR5eConfig(PluginConfig):
    host: str = "127.0.0.1"
    #: Ports default to devices/ur5e [protocol]; 0 (or unset, with `sim`) takes the
    #: ephemeral port of the running emulator named by `sim`.
    rtde_port: Port | None = None
    dashboard_port: Port | None = None
    script_port: Port | None = None
    #: A `[sim.NAME]` UR controller emulator of the same pipeline.
    sim: str | None = None
    device: str = "ur5e"
    frequency: Annotated[float, Field(gt=0.0, le=500.0)] = 500.0
    #: Connect and reply timeout, s.
    timeout: Annotated[float, Field(gt=0.0)] = 2.0
    #: While active, a stream silent for longer than this is a fault, s.
    stream_timeout: Annotated[float, Field(gt=0.0)] = 0.1
    #: Seconds for the control script to report that it runs.
    script_timeout: Annotated[float, Field(gt=0.0)] = 5.0
    #: Power on and release the brakes when the robot is not running (the joints click
    #: and may sag slightly): only with the arm clear.
    power_on: bool = False
    power_on_timeout: Annotated[float, Field(gt=0.0)] = 60.0
    #: Reconnect attempts after the connection drops while inactive.
    reconnect_attempts: Annotated[int, Field(ge=0)] = 3
    #: Wait before the first reconnect, doubled after each failure, s.
    reconnect_backoff: Annotated[float, Field(ge=0.0)] = 0.2


@dataclass(frozen=True, slots=True)
class URState:
    """Everything the driver streams, as received at `t` (`time.monotonic()`)."""

    t: float
    timestamp: float
    q: Vector
    dq: Vector
    tcp_pose: Vector  # x, y, z (m), rotation vector (rad), base frame
    tcp_force: Vector  # Fx, Fy, Fz (N), Mx, My, Mz (N m) at the tool
    robot_mode: int
    safety_mode: int
    runtime_state: int
    speed_scaling: float
    script_state: int  # the control script's state register
    watchdog_echo: int  # the last watchdog value the script applied
    script_running: bool

    @property
    def faults(self) -> tuple[str, ...]:
        faults = []
        if self.safety_mode not in (SafetyMode.NORMAL, SafetyMode.REDUCED):
            faults.append(f"safety {mode_name(SafetyMode, self.safety_mode)}")
        if self.robot_mode != RobotMode.RUNNING:
            faults.append(f"robot {mode_name(RobotMode, self.robot_mode)}")
        if not self.script_running:
            faults.append(f"program {mode_name(RuntimeState, self.runtime_state)}")
        return tuple(faults)


class UR5e(Arm):
    """Cartesian twist (speedl) and joint velocity (speedj), state at 500 Hz."""

    Config = UR5eConfig

    def __init__(
        self, config: UR5eConfig, *, name: str = "arm", sim: SimContext | None = None
    ) -> None:
        super().__init__(config, name=name, sim=sim)
        self.settings = config
        self._lock = threading.Lock()
        self._client: RTDEClient | None = None
        self._dashboard: Dashboard | None = None
        self._protocol: ScriptProtocol | None = None
        self._script = ""
        self._script_sent = False
        self._beat = 0
        self._moving = False  # motion allowed: set on activate, cleared on deactivate
        self._error: AssistioError | None = None
        self._closed = threading.Event()
        self._reconnector: threading.Thread | None = None
        self._inputs: Recipe | None = None
        self._at: dict[str, int] = {}
        self.host = config.host
        self.ports: dict[str, int] = {}
        self.controller_version: ControllerVersion | None = None
        self.reconnects = 0

    @property
    def capabilities(self) -> ArmCapabilities:
        return ArmCapabilities(
            device=self.settings.device,
            dof=6,
            modes=frozenset({CommandMode.TWIST, CommandMode.JOINT_VELOCITY}),
            rate_hz=self.settings.frequency,
            wrench_frame=TCP_FRAME,
        )

    # Lifecycle -----------------------------------------------------------------------------
    def _on_configure(self) -> None:
        cfg, limits = self.settings, self.description.limits
        assert limits is not None  # arms always have limits
        self._protocol = ScriptProtocol.from_protocol(self.description.protocol)
        self._script = control_script(self._protocol, limits)
        self.ports = self._resolve_ports()
        self._closed.clear()
        self._error = None  # a fault of an earlier connection: recover() configures again
        try:
            self._dashboard = Dashboard(
                self.host, self.ports["dashboard_port"], timeout=cfg.timeout
            )
            self._check_robot(self._dashboard)
            self._client = self._connect()
        except BaseException:
            self._on_close()
            raise

    def _on_activate(self) -> None:
        with self._lock:
            client = self._client
            if client is None or not client.streaming or self._reconnector is not None:
                raise DeviceFault(f"{self.name}: UR5e is not connected (reconnecting?)")
            self._check()
            self._moving = True
        try:
            super()._on_activate()
        except BaseException:
            self._moving = False
            raise

    def _on_deactivate(self) -> None:
        try:
            super()._on_deactivate()
        finally:
            self._moving = False

    def _on_close(self) -> None:
        self._closed.set()
        with self._lock:
            client, self._client = self._client, None
            reconnector, self._reconnector = self._reconnector, None
            dashboard, self._dashboard = self._dashboard, None
        if reconnector is not None and reconnector is not threading.current_thread():
            reconnector.join()
        if client is not None:
            if client.streaming:  # leave the controller's RTDE server idle, not cut off
                with contextlib.suppress(AssistioError):
                    client.pause()
            client.close()
        if dashboard is not None:
            if self._script_sent:  # end our script, never another client's program
                with contextlib.suppress(AssistioError):
                    dashboard.stop()
            dashboard.close()
        self._script_sent = False

    # Arm -----------------------------------------------------------------------------------
    def _read(self) -> ArmState:
        state = self.robot_state()
        # actual_TCP_force: the force and torque at the TCP, in base-frame coordinates.
        wrench = Wrench(state.t, state.tcp_force, TCP_FRAME)
        return ArmState(state.t, state.q, state.dq, wrench=wrench, faults=state.faults)

    def robot_state(self) -> URState:
        """The latest package in full, with the TCP pose and the modes."""
        client = self._client
        package = client.latest if client is not None else None
        if package is None:
            raise DeviceFault(f"{self.name}: no UR5e state received yet")
        return self._decode(package)

    def next_state(self, timeout: float | None = None) -> URState:
        """Block until the next package arrives: paces a loop on the controller's clock."""
        client = self._client
        if client is None:
            raise DeviceFault(f"{self.name}: UR5e is not connected")
        return self._decode(client.wait_package(timeout or self.settings.timeout))

    def _seed(self, state: ArmState) -> None:
        """Hold still: zero joint speed with a fresh watchdog, whatever was commanded before."""
        self._send(self._codes.mode_speedj, np.zeros(6))

    def _write(self, command: ArmCommand) -> ArmCommand:
        if command.joint is not None:
            if command.joint.mode != "velocity":
                raise ConfigurationError(f"{self.name}: accepts joint velocities, not positions")
            values = self._send(self._codes.mode_speedj, command.joint.values)
            return ArmCommand(joint=JointCommand(command.joint.t, values))
        if command.twist is not None:
            values = self._send(self._codes.mode_speedl, command.twist.values)
            return ArmCommand(twist=Twist(command.twist.t, values))
        return ArmCommand()  # nothing to move: the watchdog stops the arm if this lasts

    def _stop(self, command: ArmCommand) -> ArmCommand:
        values = self._send(self._codes.mode_stop, np.zeros(6))
        return ArmCommand(
            joint=JointCommand(time.monotonic(), values), stop=True, reasons=list(command.reasons)
        )

    def _check(self) -> None:
        """Raise a latched fault (a safety stop or the script ending while active, a controller
        error, a lost connection), or a stream that went silent while active."""
        error = self._error
        if error is not None:
            raise error
        client = self._client
        if self._state is not State.ACTIVE or client is None:
            return
        latest = client.latest
        age = time.monotonic() - latest.t if latest is not None else float("inf")
        if age > self.settings.stream_timeout:
            raise DeviceFault(
                f"{self.name}: no RTDE data for {age:.3f} s "
                f"(limit {self.settings.stream_timeout:.3f} s)"
            )

    @property
    def stream_stats(self) -> StreamStats:
        """Packages, timestamp gaps and text messages of the current connection."""
        client = self._client
        return client.stats if client is not None else StreamStats()

    # Commands ------------------------------------------------------------------------------
    @property
    def _codes(self) -> ScriptProtocol:
        if self._protocol is None:
            raise DeviceFault(f"{self.name}: UR5e is not configured")
        return self._protocol

    def _send(self, mode: int, values: Vector) -> Vector:
        """Write the command registers with the next watchdog count; returns what was sent.

        Acceleration and servo time are 0: the script uses the description's limits."""
        client, inputs = self._client, self._inputs
        if client is None or inputs is None:
            raise DeviceFault(f"{self.name}: UR5e is not connected")
        values = np.asarray(values, dtype=float)
        if values.shape != (6,) or not np.isfinite(values).all():
            raise ValueError(f"{self.name}: expected 6 finite values, got {values!r}")
        self._beat = (self._beat + 1) & 0x7FFFFFFF
        client.send(inputs, (mode, self._beat, *values.tolist(), 0.0, 0.0))
        return values

    # Connection ----------------------------------------------------------------------------
    def _resolve_ports(self) -> dict[str, int]:
        cfg, protocol = self.settings, self.description.protocol
        ports: dict[str, int] = {}
        for key in PORT_KEYS:
            port = getattr(cfg, key)
            if port or (port is None and cfg.sim is None):
                ports[key] = port or int(protocol[key])
            else:
                ports[key] = int(getattr(self._emulator(), key))
        return ports

    def _emulator(self) -> URControllerEmulator:
        name = self.settings.sim
        if name is None:
            raise ConfigurationError(
                f"{self.name}: a port of 0 needs `sim`, the [sim.NAME] UR emulator to ask"
            )
        if self.sim is None:
            raise DeviceNotFoundError(f"{self.name}: sim = {name!r}, but no simulators run")
        return self.sim.require(  # type: ignore[type-abstract]
            name, URControllerEmulator, wanted_by=f"{self.name} sim",
            what="a UR controller emulator (it has no rtde_port, dashboard_port, script_port)",
        )  # fmt: skip

    def _check_robot(self, dashboard: Dashboard) -> None:
        """Remote control, powered and running, and no safety stop, before any program."""
        where = f"{self.name}: UR5e at {self.host}"
        dashboard.require_remote_control()
        fault = safety_fault(dashboard.safety_status(), where)
        if fault is not None:  # first: an emergency stop also powers the arm off
            raise fault
        mode = dashboard.robot_mode()
        if mode != RobotMode.RUNNING.name:
            if not self.settings.power_on:
                raise DeviceFault(
                    f"{where} is {mode}: power it on and release the brakes on the pendant "
                    "(or set power_on = true with the arm clear)"
                )
            self._power_on(dashboard)

    def _power_on(self, dashboard: Dashboard) -> None:
        deadline = time.monotonic() + self.settings.power_on_timeout
        for command, reached in (
            (dashboard.power_on, RobotMode.IDLE),
            (dashboard.brake_release, RobotMode.RUNNING),
        ):
            command()
            while (mode := dashboard.robot_mode()) != reached.name:
                if time.monotonic() > deadline:
                    raise DeviceFault(f"{self.name}: UR5e still {mode}, waiting for {reached.name}")
                time.sleep(0.1)

    def _connect(self) -> RTDEClient:
        """A started RTDE connection with both recipes, and a running control script."""
        cfg, codes = self.settings, self._codes
        client = RTDEClient(self.host, self.ports["rtde_port"], timeout=cfg.timeout)
        try:
            client.negotiate()
            version = client.controller_version()
            if version.major < _MIN_CONTROLLER_MAJOR:
                raise DeviceFault(
                    f"{self.name}: controller {version} is not an e-Series (5.x) controller"
                )
            self.controller_version = version
            outputs = client.setup_outputs([*OUTPUTS, *codes.outputs()], cfg.frequency)
            self._inputs = client.setup_inputs(codes.inputs())
            self._at = {name: outputs.index(name) for name in outputs.names}
            client.on_package = self._watch
            client.on_text = self._text
            client.on_lost = self._lost
            client.start()
            if not self._decode(client.wait_package(cfg.timeout)).script_running:
                self._upload_script()
                self._wait_script(client)
        except BaseException:
            client.close()
            raise
        return client

    def _upload_script(self) -> None:
        address = (self.host, self.ports["script_port"])
        try:
            with socket.create_connection(address, timeout=self.settings.timeout) as sock:
                sock.sendall(self._script.encode("ascii"))
            self._script_sent = True
        except OSError as exc:
            raise DeviceNotFoundError(
                f"{self.name}: UR script port {self.host}:{address[1]}: {exc}"
            ) from None

    def _wait_script(self, client: RTDEClient) -> None:
        deadline = time.monotonic() + self.settings.script_timeout
        while True:
            package = client.wait_package(self.settings.timeout)
            if self._decode(package).script_running:
                return
            if self._error is not None:
                raise self._error
            if time.monotonic() > deadline:
                raise DeviceFault(
                    f"{self.name}: the control script did not start within "
                    f"{self.settings.script_timeout:.1f} s; is another program running?"
                )

    def _decode(self, package: Package) -> URState:
        v, at, codes = package.values, self._at, self._codes
        script_state = int(v[at[f"output_int_register_{codes.state_register}"]])  # type: ignore[arg-type]
        runtime_state = int(v[at["runtime_state"]])  # type: ignore[arg-type]
        return URState(
            t=package.t,
            timestamp=float(v[at["timestamp"]]),  # type: ignore[arg-type]
            q=np.array(v[at["actual_q"]]),
            dq=np.array(v[at["actual_qd"]]),
            tcp_pose=np.array(v[at["actual_TCP_pose"]]),
            tcp_force=np.array(v[at["actual_TCP_force"]]),
            robot_mode=int(v[at["robot_mode"]]),  # type: ignore[arg-type]
            safety_mode=int(v[at["safety_mode"]]),  # type: ignore[arg-type]
            runtime_state=runtime_state,
            speed_scaling=float(v[at["speed_scaling"]]),  # type: ignore[arg-type]
            script_state=script_state,
            watchdog_echo=int(v[at[f"output_int_register_{codes.watchdog_echo_register}"]]),  # type: ignore[arg-type]
            script_running=(
                runtime_state == RuntimeState.PLAYING and script_state != codes.state_stopped
            ),
        )

    # Receive-thread callbacks ---------------------------------------------------------------
    def _watch(self, package: Package) -> None:
        """Latch a safety stop, or the script ending, while motion is allowed."""
        if not self._moving or self._error is not None:
            return
        safety = package.values[self._at["safety_mode"]]
        fault = safety_fault(safety, f"{self.name}: UR5e")  # type: ignore[arg-type]
        if fault is None and package.values[self._at["runtime_state"]] != RuntimeState.PLAYING:
            fault = DeviceFault(f"{self.name}: the UR5e control script stopped running")
        if fault is not None:
            self._error = fault

    def _text(self, message: TextMessage) -> None:
        if message.is_error and self._error is None:
            self._error = DeviceFault(f"{self.name}: UR controller: {message}")

    def _lost(self, cause: BaseException) -> None:
        """The stream ended: a fault while active, else reconnect in the background."""
        with self._lock:
            if self._closed.is_set():
                return
            if self._moving:
                self._error = DeviceFault(
                    f"{self.name}: RTDE connection lost while active ({cause}); the watchdog "
                    "stops the arm, and the driver does not resume motion by itself"
                )
                return
            self._reconnector = threading.Thread(
                target=self._reconnect, args=(cause,), name=f"assistio-{self.name}-reconnect",
                daemon=True,
            )
            self._reconnector.start()

    def _reconnect(self, cause: BaseException) -> None:
        last: BaseException = cause
        delay = self.settings.reconnect_backoff
        for _ in range(self.settings.reconnect_attempts):
            if self._closed.wait(delay):
                return
            delay *= 2
            try:
                client = self._connect()
            except (AssistioError, OSError) as exc:
                last = exc
                continue
            with self._lock:
                old, self._client, self._reconnector = self._client, client, None
                if self._closed.is_set():
                    client.close()
                    return
            self.reconnects += 1
            if old is not None:
                old.close()
            return
        with self._lock:
            self._reconnector = None
            self._error = DeviceFault(
                f"{self.name}: RTDE connection lost and {self.settings.reconnect_attempts} "
                f"reconnect attempts failed: {last}"
            )

