"""From a validated configuration to stages, and the load-time check of the chain."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

from assistio.arm import Arm, CommandMode
from assistio.config import PipelineConfig, StageConfig
from assistio.devices import DeviceDescription
from assistio.errors import ConfigurationError
from assistio.filter import Filter
from assistio.frame import COMMAND_SIGNALS, INPUT_SIGNALS
from assistio.interface import Interface
from assistio.plugin import Plugin
from assistio.safety import AgeLimits
from assistio.sim import SimContext, Simulator


@dataclass(frozen=True, slots=True)
class ChainReport:
    """What `assistio check` prints: the signals each stage adds, and warnings."""

    stages: list[tuple[str, tuple[str, ...], tuple[str, ...]]]
    commands: tuple[str, ...]
    ages: AgeLimits
    warnings: list[str] = field(default_factory=list)


def _where(config: PipelineConfig, stage: StageConfig) -> str:
    return f"{config.path}: [{stage.table}] ({stage.plugin})"


def make_interface(config: PipelineConfig, sim: SimContext | None) -> Interface:
    stage = config.interface
    if not issubclass(stage.cls, Interface):
        raise ConfigurationError(f"{_where(config, stage)}: is not an Interface")
    return stage.cls(stage.options, name=stage.name, sim=sim)


def make_arm(config: PipelineConfig, sim: SimContext | None) -> Arm:
    stage = config.arm
    if not issubclass(stage.cls, Arm):
        raise ConfigurationError(f"{_where(config, stage)}: is not an Arm")
    return stage.cls(stage.options, name=stage.name, sim=sim)


def make_filters(config: PipelineConfig) -> list[Filter]:
    filters = []
    for stage in config.filters:
        if not issubclass(stage.cls, Filter):
            raise ConfigurationError(f"{_where(config, stage)}: is not a Filter")
        filters.append(stage.cls(stage.options, name=stage.name))
    return filters


def make_sims(config: PipelineConfig, context: SimContext) -> list[Simulator]:
    sims = []
    for stage in config.sims:
        if not issubclass(stage.cls, Simulator):
            raise ConfigurationError(f"{_where(config, stage)}: is not a simulator")
        sims.append(stage.cls(stage.options, context, stage.name))
    return sims


def require_simulated_clock(
    config: PipelineConfig,
    interface: Interface,
    arm: Arm,
    sims: Sequence[Simulator],
    filters: Sequence[Filter],
) -> None:
    """Refuse a simulated-clock pipeline with a part that keeps real time, naming each."""
    parts: list[tuple[str, Plugin]] = [("[interface]", interface), ("[arm]", arm)]
    parts += [(f"[sim.{sim.name}]", sim) for sim in sims]
    parts += [(f"[[filters]] {flt.name}", flt) for flt in filters]
    real = [f"{where} {type(part).__name__}" for where, part in parts
            if not part.runs_on_simulated_clock()]  # fmt: skip
    if real:
        raise ConfigurationError(
            f"{config.path}: [pipeline] clock: 'simulated' needs simulated devices; "
            f"these run in real time: {', '.join(real)}"
        )


def check_chain(config: PipelineConfig) -> ChainReport:
    """Every filter input is produced upstream, no signal has two unrelated writers, the arm
    accepts what comes out (within limits its description gives), the age limits are
    within what the arm can hold, and on the simulated clock every part can run on it.

    Only constructors run here: no device opens and no simulator starts.
    """
    try:
        arm = make_arm(config, None)
    except ConfigurationError as exc:
        raise ConfigurationError(f"{_where(config, config.arm)}: {exc}") from None
    interface = make_interface(config, None)
    caps = arm.capabilities
    # Who writes each signal so far: the devices first, then each filter in order.
    writers = {"sample": interface.name, "state": arm.name}
    writers |= {"pose": interface.name} if interface.info.has_pose else {}
    writers |= {"wrench": arm.name} if caps.wrench_frame else {}
    writers |= {"sensors": arm.name} if caps.sensors else {}
    stages: list[tuple[str, tuple[str, ...], tuple[str, ...]]] = []
    for stage in config.filters:
        if not issubclass(stage.cls, Filter):
            raise ConfigurationError(f"{_where(config, stage)}: is not a Filter")
        reads, writes = stage.cls.ports(stage.options)
        _check_ports(config, stage, reads, writes, writers)
        writers |= dict.fromkeys(writes, stage.name)
        stages.append((stage.name, tuple(reads), tuple(writes)))
    if config.pipeline.clock == "simulated":
        sims = make_sims(config, SimContext(config.base_dir))
        require_simulated_clock(config, interface, arm, sims, make_filters(config))
    commands = tuple(s for s in COMMAND_SIGNALS if s in writers)
    accepted = [s for s in commands if caps.accepts(s)]
    modes = ", ".join(sorted(caps.modes))
    if not accepted:
        raise ConfigurationError(
            f"{_where(config, config.arm)}: no stage produces a command this arm accepts "
            f"(arm modes: {modes}; produced: {', '.join(commands) or 'no command'})"
        )
    if "impedance" in accepted:
        _check_impedance_limits(config, arm)
    warnings = [
        f"{s} commands are produced but {config.arm.plugin} does not accept them; they are dropped"
        for s in commands
        if s not in accepted
    ]
    ages = age_limits(config, arm.description, interface.info.rate_hz, caps.rate_hz)
    return ChainReport(stages, commands, ages, warnings)


def _check_ports(
    config: PipelineConfig,
    stage: StageConfig,
    reads: Sequence[str],
    writes: Sequence[str],
    writers: dict[str, str],
) -> None:
    where = _where(config, stage)
    missing = [r for r in reads if r not in writers]
    if missing:
        raise ConfigurationError(
            f"{where}: reads {', '.join(missing)}, which no earlier stage produces "
            f"(available: {', '.join(sorted(writers))})"
        )
    measured = [w for w in writes if w in INPUT_SIGNALS]
    if measured:
        raise ConfigurationError(
            f"{where}: writes {', '.join(measured)}: what the devices measured is not "
            "writable by filters (the safety stage checks it as measured)"
        )
    for signal in writes:
        if signal in writers and signal not in reads:
            raise ConfigurationError(
                f"{where}: writes {signal}, which {writers[signal]} already writes; a filter "
                f"may only change a signal it also reads (declare {signal!r} in its reads to "
                "modify it)"
            )


def _check_impedance_limits(config: PipelineConfig, arm: Arm) -> None:
    """An impedance command is only ever sent within limits the description gives."""
    limits = arm.description.limits
    impedance = limits.impedance if limits is not None else None
    spaces = {CommandMode.CARTESIAN_IMPEDANCE: "cartesian", CommandMode.JOINT_IMPEDANCE: "joint"}
    for mode, space in spaces.items():
        if mode in arm.capabilities.modes and (impedance is None or not getattr(impedance, space)):
            raise ConfigurationError(
                f"{_where(config, config.arm)}: impedance commands are produced but the "
                f"description of {arm.description.name} has no {space} impedance limits "
                f"([limits.impedance] in {arm.description.path / 'device.toml'})"
            )


def age_limits(
    config: PipelineConfig, description: DeviceDescription, interface_hz: float, arm_hz: float
) -> AgeLimits:
    """The oldest command, sample and state the run may act on, each within the arm's hold.

    A default (a few periods of the loop, or of the device when it is slower) is capped by
    the arm's `max_command_hold`; a configured value above it is an error.
    """
    assert description.limits is not None
    hold = description.limits.max_command_hold
    source = f"{description.path / 'device.toml'} [limits] max_command_hold"
    pipeline, safety = config.pipeline, config.safety
    if pipeline.period > hold:
        raise ConfigurationError(
            f"{config.path}: [pipeline] rate: one period ({pipeline.period:.3f} s) is longer "
            f"than {description.name} may hold a command ({hold:g} s, {source})"
        )

    def limit(table: str, key: str, given: float | None, default: float) -> float:
        if given is None:
            return min(default, hold)
        if given > hold:
            raise ConfigurationError(
                f"{config.path}: [{table}] {key}: {given:g} s is longer than {description.name} "
                f"may hold a command ({hold:g} s, {source})"
            )
        return given

    command = limit("pipeline", "max_command_age", pipeline.max_command_age,
                    pipeline.command_age_limit)  # fmt: skip
    return AgeLimits(
        command=command,
        sample=limit(
            "safety", "max_sample_age", safety.max_sample_age, max(command, 3.0 / interface_hz)
        ),
        state=limit("safety", "max_state_age", safety.max_state_age, max(command, 3.0 / arm_hz)),
    )
