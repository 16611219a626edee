"""`ideal-arm`: the world's simulated arm exposed directly as an Arm.

No wire protocol: this is the reference for core tests and for comparing a real
driver against perfect execution. Commands go straight to the world, which stops
the arm itself once a command is older than `command_timeout`.
"""

from __future__ import annotations

import numpy as np

from assistio import clock, devices
from assistio.arm import Arm, ArmCapabilities, CommandMode
from assistio.errors import ConfigurationError, DeviceFault, DeviceNotFoundError
from assistio.messages import ArmCommand, ArmState, GripperCommand, JointCommand
from assistio.plugin import PluginConfig
from assistio.sim import SimContext
from assistio_sims.world import World, WorldSim


class IdealArmConfig(PluginConfig):
    #: The `[sim.NAME]` table whose world this arm moves.
    world: str = "world"
    #: Device description of the arm; must match the world's.
    device: str = "generic-6dof"


class IdealArm(Arm):
    """Joint velocity and gripper commands, executed exactly by the world."""

    Config = IdealArmConfig

    def runs_on_simulated_clock(self) -> bool:
        return True

    def __init__(
        self, config: IdealArmConfig, *, name: str = "arm", sim: SimContext | None = None
    ) -> None:
        super().__init__(config, name=name, sim=sim)
        self._world: World | None = None

    @property
    def capabilities(self) -> ArmCapabilities:
        config: IdealArmConfig = self.config  # type: ignore[assignment]
        description = devices.load(config.device)
        assert description.limits is not None  # arms always have limits
        rate = self._world.rate_hz if self._world else description.rates.get("control_hz", 1e3)
        return ArmCapabilities(
            device=description.name,
            dof=len(description.limits.joint_velocity),
            modes=frozenset({CommandMode.JOINT_VELOCITY, CommandMode.GRIPPER}),
            rate_hz=float(rate),
        )

    @property
    def world(self) -> World:
        if self._world is None:
            raise DeviceNotFoundError(f"{self.name}: not configured")
        return self._world

    def _on_configure(self) -> None:
        config: IdealArmConfig = self.config  # type: ignore[assignment]
        if self.sim is None:
            raise DeviceNotFoundError(
                f"{self.name}: ideal-arm needs a simulated world: add a [sim.{config.world}] table"
            )
        world = self.sim.require(config.world, WorldSim, wanted_by=f"{self.name} world",
                                 what="a world").world  # fmt: skip
        expected = self.description.urdf
        if world.model.urdf != expected:
            raise ConfigurationError(
                f"{self.name}: device {config.device!r} does not match the world's arm "
                f"({world.model.urdf})"
            )
        self._world = world

    def _seed(self, state: ArmState) -> None:
        """A velocity arm holds still on activation, whatever the world was last told."""
        world = self.world
        world.set_joint_velocity(np.zeros(world.model.dof))
        world.set_gripper_velocity(0.0)

    def _check(self) -> None:
        """The world is this arm's device: its stopping or failing is a lost connection."""
        world = self._world
        if world is None:
            return
        config: IdealArmConfig = self.config  # type: ignore[assignment]
        where = f"{self.name}: the simulated world [sim.{config.world}]"
        try:
            world.check()
        except Exception as exc:
            raise DeviceFault(f"{where} failed: {type(exc).__name__}: {exc}") from exc
        if not world.running:
            raise DeviceFault(f"{where} stopped")

    def _on_close(self) -> None:
        if self._world is not None:
            self._world.set_joint_velocity(np.zeros(self._world.model.dof))
            self._world.set_gripper_velocity(0.0)
        self._world = None

    def _read(self) -> ArmState:
        s = self.world.state()
        return ArmState(clock.now(), s.q, s.dq, gripper=s.gripper)

    def _write(self, command: ArmCommand) -> ArmCommand:
        world = self.world
        sent = ArmCommand()
        try:
            if command.joint is not None:
                if command.joint.mode != "velocity":
                    raise ConfigurationError(f"{self.name}: accepts joint velocities only")
                world.set_joint_velocity(command.joint.values, max_age=self.command_timeout)
                sent.joint = command.joint
            if command.gripper is not None:
                world.set_gripper_velocity(command.gripper.velocity, max_age=self.command_timeout)
                sent.gripper = command.gripper
        except ValueError as exc:  # the world refused it (wrong length, not finite)
            raise ValueError(f"{self.name}: {exc}") from None
        return sent

    def _stop(self, command: ArmCommand) -> ArmCommand:
        world = self.world
        now = clock.now()
        world.set_joint_velocity(np.zeros(world.model.dof))
        world.set_gripper_velocity(0.0)
        return ArmCommand(
            joint=JointCommand(now, np.zeros(world.model.dof)),
            gripper=GripperCommand(now, 0.0),
            stop=True,
            reasons=list(command.reasons),
        )
