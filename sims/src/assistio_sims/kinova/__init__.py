"""A Kinova Jaco Gen2 (j2s7s300) emulator behind the Kinova SDK's C API (see `emulator`)."""

from assistio_sims.kinova.emulator import KinovaEmulator, KinovaEmulatorConfig

__all__ = ["KinovaEmulator", "KinovaEmulatorConfig"]
