"""From a validated configuration to stages, and the load-time check of the chain."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

from assistio.arm import Arm
from assistio.config import PipelineConfig, StageConfig
from assistio.errors import ConfigurationError
from assistio.filter import Filter
from assistio.frame import COMMAND_SIGNALS
from assistio.interface import Interface
from assistio.plugin import Plugin
from assistio.sim import SimContext, Simulator


@dataclass(frozen=True, slots=True)
class ChainReport:
    """What `assistio check` prints: the signals each stage adds, and warnings."""

    stages: list[tuple[str, tuple[str, ...], tuple[str, ...]]]
    commands: tuple[str, ...]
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
    """Every filter input is produced upstream, the arm accepts what comes out, and on
    the simulated clock every part can run on it.

    Only constructors run here: no device opens and no simulator starts.
    """
    produced = {"sample", "state"}
    stages: list[tuple[str, tuple[str, ...], tuple[str, ...]]] = []
    for stage in config.filters:
        if not issubclass(stage.cls, Filter):
            raise ConfigurationError(f"{_where(config, stage)}: is not a Filter")
        reads, writes = stage.cls.ports(stage.options)
        missing = [r for r in reads if r not in produced]
        if missing:
            raise ConfigurationError(
                f"{_where(config, stage)}: reads {', '.join(missing)}, which no earlier stage "
                f"produces (available: {', '.join(sorted(produced))})"
            )
        produced.update(writes)
        stages.append((stage.name, tuple(reads), tuple(writes)))
    try:
        arm = make_arm(config, None)
    except ConfigurationError as exc:
        raise ConfigurationError(f"{_where(config, config.arm)}: {exc}") from None
    caps = arm.capabilities
    if config.pipeline.clock == "simulated":
        sims = make_sims(config, SimContext(config.base_dir))
        require_simulated_clock(config, make_interface(config, None), arm, sims,
                                make_filters(config))  # fmt: skip
    commands = tuple(s for s in COMMAND_SIGNALS if s in produced)
    accepted = [s for s in commands if caps.accepts(s)]
    modes = ", ".join(sorted(caps.modes))
    if not accepted:
        raise ConfigurationError(
            f"{_where(config, config.arm)}: no stage produces a command this arm accepts "
            f"(arm modes: {modes}; produced: {', '.join(commands) or 'no command'})"
        )
    warnings = [
        f"{s} commands are produced but {config.arm.plugin} does not accept them; they are dropped"
        for s in commands
        if s not in accepted
    ]
    return ChainReport(stages, commands, warnings)
