"""A Universal Robots e-Series controller emulator: RTDE, dashboard and script ports."""

from assistio_sims.ur.emulator import UR5eEmulator, UR5eEmulatorConfig

__all__ = ["UR5eEmulator", "UR5eEmulatorConfig"]
