"""One exception hierarchy, so a caller can catch everything assistio raises on purpose."""

from __future__ import annotations


class AssistioError(Exception):
    """Base of every error assistio raises deliberately."""


class ConfigurationError(AssistioError):
    """A pipeline or device description is malformed; the message names file, table and key."""


class PluginNotFoundError(ConfigurationError):
    """A pipeline names a plugin that no installed distribution registers."""


class PluginLoadError(AssistioError):
    """A registered plugin failed to import; the message names its distribution."""


class DeviceNotFoundError(AssistioError):
    """A device is not connected or not accessible (the message says what to do)."""


class LifecycleError(AssistioError):
    """An illegal lifecycle transition, or a command outside the ACTIVE state."""


class ProtocolError(AssistioError):
    """Bytes on the wire do not follow the device protocol."""


class DeviceFault(AssistioError):
    """The device reported a fault or stopped answering."""


class SafetyStop(AssistioError):
    """The safety stage stopped the arm and the run cannot continue."""


class ContractViolation(AssistioError):
    """A plugin broke what it declared, e.g. a filter changed a signal it does not write."""


class ClockDeadlock(AssistioError):
    """Every thread on a simulated clock waits for something none of them will do."""
