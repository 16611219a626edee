"""`assistio-sims reach`: run the sip/puff reach pipeline until the simulated user is done.

A goal that times out is a result of the experiment, not an error: the run still
succeeds and the report says which goals were reached, how fast, and with how many
mode switches, intended and unintended.
"""

from __future__ import annotations

import sys
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from assistio import config
from assistio.config import PipelineConfig, StageConfig
from assistio.errors import ConfigurationError
from assistio.runner import EXIT_OK, RunResult
from assistio.sim import SimContext
from assistio.status import StatusLine
from assistio_sims.operators.sip_puff_user import GoalResult, SipPuffUser, SipPuffUserConfig
from assistio_sims.trial import run_trial, sim_stage

#: The shipped pipeline (in a source checkout or an editable install).
PIPELINE = Path(__file__).resolve().parents[2] / "studies" / "sip_puff_reach.toml"
# Start-up and shutdown on top of the goals' own timeouts bound the whole run.
_SLACK_S = 30.0


@dataclass(frozen=True, slots=True)
class ReachReport:
    """The outcome of one run: per-goal results and how the run itself ended."""

    severity: str
    seed: int
    goals: int
    results: list[GoalResult]
    run: RunResult
    finished: bool

    @property
    def exit_code(self) -> int:
        """0 when the run worked, whether or not every goal was reached."""
        if self.finished and not self.run.shutdown_errors:
            return EXIT_OK  # the stop was ours, asked for once the user was done
        return self.run.exit_code

    @property
    def reached(self) -> int:
        return sum(r.reached for r in self.results)


def load(
    path: str | Path = PIPELINE,
    *,
    severity: str | None = None,
    seed: int | None = None,
    timeout: float | None = None,
) -> PipelineConfig:
    """The pipeline with the user's severity, seed and per-goal timeout overridden."""
    path = Path(path)
    cfg = config.load(path)
    stage = user_stage(cfg)
    overrides = {"severity": severity, "seed": seed, "timeout_s": timeout}
    overrides = {k: v for k, v in overrides.items() if v is not None}
    if not overrides:
        return cfg
    raw: dict[str, Any] = tomllib.loads(path.read_text(encoding="utf-8"))
    raw["sim"][stage.table.removeprefix("sim.")].update(overrides)
    return config.build(raw, path)


def user_stage(cfg: PipelineConfig) -> StageConfig:
    """The pipeline's one `sip-puff-user` simulator."""
    return sim_stage(cfg, SipPuffUser, "sip-puff-user")


def run(
    cfg: PipelineConfig,
    *,
    record: str | Path | None = None,
    status: StatusLine | None = None,
) -> ReachReport:
    """Run until every goal is reached or timed out (or the run fails)."""
    stage = user_stage(cfg)
    options: SipPuffUserConfig = stage.options  # type: ignore[assignment]
    bound = options.timeout_s * len(options.goals) + _SLACK_S

    def done(context: SimContext) -> bool:
        return context.require(stage.name, SipPuffUser, wanted_by="the reach trial").finished

    trial = run_trial(cfg, done, duration=bound, record=record, status=status)
    results: list[GoalResult] = []
    for sim in trial.runner.sims:
        if isinstance(sim, SipPuffUser):
            results = sim.results()
    return ReachReport(
        str(options.severity), options.seed, len(options.goals), results, trial.run,
        trial.finished,
    )


def format_report(report: ReachReport) -> str:
    """Per goal: reached or timed out, time, mode switches intended and unintended."""
    lines = [f"sip/puff reach, {report.severity}, seed {report.seed}:"]
    for r in report.results:
        outcome = "reached  " if r.reached else "timed out"
        left = "" if r.reached else f", {r.position_error:.3f} m and {r.angle_error:.2f} rad off"
        lines.append(
            f"  goal {r.index + 1}: {outcome} {r.time_s:6.1f} s   mode switches: "
            f"{r.intended_switches} intended ({r.missed_switches} missed), "
            f"{r.unintended_switches} unintended{left}"
        )
    for index in range(len(report.results), report.goals):
        lines.append(f"  goal {index + 1}: not started")
    intended = sum(r.intended_switches for r in report.results)
    unintended = sum(r.unintended_switches for r in report.results)
    total = sum(r.time_s for r in report.results)
    lines.append(
        f"  {report.reached}/{report.goals} goals reached in {total:.1f} s; "
        f"mode switches: {intended} intended, {unintended} unintended"
    )
    if report.exit_code != EXIT_OK:
        lines.append(f"  run failed: {report.run.reason}")
    return "\n".join(lines)


def main(
    path: str | Path = PIPELINE,
    *,
    severity: str | None = None,
    seed: int | None = None,
    timeout: float | None = None,
    record: str | Path | None = None,
) -> int:
    """Load, run and print; the exit code of the `reach` subcommand."""
    try:
        cfg = load(path, severity=severity, seed=seed, timeout=timeout)
    except ConfigurationError as exc:
        print(f"assistio-sims reach: {exc}", file=sys.stderr)
        return 1
    report = run(cfg, record=record)
    print(format_report(report))
    return report.exit_code
