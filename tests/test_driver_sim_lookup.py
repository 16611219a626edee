"""The Jaco and UR5e drivers find their emulator by name and by what they need of it.

A driver never imports its emulator: each declares a runtime protocol of what it needs
(the Jaco the SDK library to load, the UR5e the ports) and asks the pipeline's
`SimContext` for it. A `sim` naming something else, or nothing that runs, is one line.
"""

from __future__ import annotations

from collections.abc import Callable

import pytest

from assistio.arm import Arm
from assistio.errors import ConfigurationError, DeviceNotFoundError
from assistio.lifecycle import State
from assistio.sim import SimContext, Simulator
from assistio_kinova.driver import Jaco, JacoConfig, JacoEmulator
from assistio_sims.kinova import KinovaEmulator, KinovaEmulatorConfig
from assistio_sims.ur import UR5eEmulator, UR5eEmulatorConfig
from assistio_ur.driver import UR5e, UR5eConfig, URControllerEmulator


def _jaco(context: SimContext | None) -> Arm:
    return Jaco(JacoConfig(sim="emu"), sim=context)


def _ur(context: SimContext | None) -> Arm:
    return UR5e(UR5eConfig(sim="emu"), sim=context)


def _context(other: Callable[[SimContext], Simulator] | None) -> SimContext:
    """A context where `[sim.emu]` is `other` (constructed, never started), or absent."""
    context = SimContext()
    if other is not None:
        context.add("emu", other(context))
    return context


def _kinova(context: SimContext) -> Simulator:
    return KinovaEmulator(KinovaEmulatorConfig(), context, "emu")


def _ur_emulator(context: SimContext) -> Simulator:
    return UR5eEmulator(UR5eEmulatorConfig(), context, "emu")


NOT_JACO = "arm sim: [sim.emu] is not a Jaco emulator (it has no library_path)"
NOT_UR = ("arm sim: [sim.emu] is not a UR controller emulator "
          "(it has no rtde_port, dashboard_port, script_port)")  # fmt: skip
NONE_RUNNING = "arm sim: no [sim.emu] is running (running: none); list [sim.emu] before it"


@pytest.mark.parametrize(
    ("driver", "other", "message"),
    [
        (_jaco, _ur_emulator, NOT_JACO),
        (_ur, _kinova, NOT_UR),
        (_jaco, None, NONE_RUNNING),
        (_ur, None, NONE_RUNNING),
    ],
    ids=["jaco-given-a-ur", "ur-given-a-jaco", "jaco-none-running", "ur-none-running"],
)
def test_a_sim_of_another_kind_or_none_is_one_line_and_configures_nothing(
    driver: Callable[[SimContext | None], Arm],
    other: Callable[[SimContext], Simulator] | None,
    message: str,
) -> None:
    arm = driver(_context(other))
    with pytest.raises(ConfigurationError) as err:
        arm.configure()
    assert str(err.value) == message
    assert arm.state is State.UNCONFIGURED


@pytest.mark.parametrize("driver", [_jaco, _ur], ids=["jaco", "ur"])
def test_a_driver_built_without_simulators_says_so(
    driver: Callable[[SimContext | None], Arm],
) -> None:
    arm = driver(None)
    with pytest.raises(DeviceNotFoundError, match=r"^arm: sim = 'emu', but no simulators run$"):
        arm.configure()


def test_the_protocols_ask_for_what_the_emulators_offer_and_no_more() -> None:
    """Checked on attributes alone: a stand-in with just those is either emulator."""

    class Ports:
        rtde_port = dashboard_port = script_port = 30004

    class Library:
        library_path = "/tmp/libemu.so"

    assert isinstance(Ports(), URControllerEmulator) and not isinstance(Ports(), JacoEmulator)
    assert isinstance(Library(), JacoEmulator) and not isinstance(Library(), URControllerEmulator)
    assert isinstance(UR5eEmulator(UR5eEmulatorConfig(), SimContext(), "ur"), URControllerEmulator)
