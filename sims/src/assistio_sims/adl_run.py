"""`assistio-sims adl`: run the ADL pipeline until the task is judged, then report it.

A failed trial (time out, dropped cup) is a result of the experiment, not an error: the
run still exits 0 and the report says how it ended, how long it took, what was hit and
how many mode switches the person made, intended and unintended.
"""

from __future__ import annotations

import copy
import sys
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from assistio import config
from assistio.config import PipelineConfig
from assistio.errors import ConfigurationError
from assistio.runner import EXIT_OK, RunResult
from assistio.sim import SimContext
from assistio.status import StatusLine
from assistio_sims.adl import AdlResult, AdlTaskConfig, AdlTaskSim
from assistio_sims.operators.adl_policy import SubtaskRecord
from assistio_sims.operators.adl_user import SipPuffAdlUser
from assistio_sims.trial import run_trial, sim_stage

#: The shipped pipeline (in a source checkout or an editable install).
PIPELINE = Path(__file__).resolve().parents[2] / "studies" / "adl-std-map.toml"
_SLACK_S = 30.0  # start-up and shutdown on top of the task's own time limit


@dataclass(frozen=True, slots=True)
class AdlReport:
    """One trial: the task's verdict, the person's subtasks, and how the run ended."""

    severity: str
    seed: int
    result: AdlResult | None
    subtasks: list[SubtaskRecord]
    intended_switches: int
    unintended_switches: int
    run: RunResult
    finished: bool

    @property
    def exit_code(self) -> int:
        """0 when the run worked and the trial was judged, whatever the outcome."""
        if self.finished and not self.run.shutdown_errors:
            return EXIT_OK  # the stop was ours, asked for once the trial was over
        return self.run.exit_code


def load(
    path: str | Path = PIPELINE,
    *,
    severity: str | None = None,
    seed: int | None = None,
    time_limit: float | None = None,
) -> PipelineConfig:
    """The pipeline with the user's severity and seed and the task's time limit overridden."""
    cfg = config.load(path)
    if severity is None and seed is None and time_limit is None:
        return cfg
    raw = overridden(cfg, cfg.raw, severity=severity, seed=seed, time_limit=time_limit)
    return config.variant(cfg, raw)


def overridden(
    cfg: PipelineConfig,
    raw: Mapping[str, Any],
    *,
    severity: str | None = None,
    seed: int | None = None,
    time_limit: float | None = None,
) -> dict[str, Any]:
    """A copy of `raw` (tables of `cfg`) with the user and the time limit set where given.

    The user and task tables are found by plugin class, so a pipeline may name them freely.
    """
    user = sim_stage(cfg, SipPuffAdlUser, "sip-puff-adl-user")
    task = sim_stage(cfg, AdlTaskSim, "adl-task")
    out = copy.deepcopy(dict(raw))
    changes = {
        user.table: {"severity": severity, "seed": seed},
        task.table: {"time_limit": time_limit},
    }
    for table, values in changes.items():
        out["sim"][table.removeprefix("sim.")].update(
            {k: v for k, v in values.items() if v is not None}
        )
    return out


def run(
    cfg: PipelineConfig,
    *,
    record: str | Path | None = None,
    status: StatusLine | None = None,
) -> AdlReport:
    """Run until the task is judged, the person gives up, or the run fails."""
    user_stage = sim_stage(cfg, SipPuffAdlUser, "sip-puff-adl-user")
    task_stage = sim_stage(cfg, AdlTaskSim, "adl-task")
    task_options: AdlTaskConfig = task_stage.options  # type: ignore[assignment]

    def done(context: SimContext) -> bool:
        task = context.require(task_stage.name, AdlTaskSim, wanted_by="the ADL trial")
        user = context.require(user_stage.name, SipPuffAdlUser, wanted_by="the ADL trial")
        return task.finished or user.finished

    trial = run_trial(
        cfg, done, duration=task_options.time_limit + _SLACK_S, record=record, status=status
    )
    result: AdlResult | None = None
    subtasks: list[SubtaskRecord] = []
    switches = (0, 0)
    for sim in trial.runner.sims:
        if isinstance(sim, AdlTaskSim):
            try:
                result = sim.result()
            except RuntimeError:  # never started
                result = None
        elif isinstance(sim, SipPuffAdlUser):
            subtasks, switches = sim.results(), sim.switches()
    options = user_stage.options
    return AdlReport(
        str(options.severity),  # type: ignore[attr-defined]
        int(options.seed),  # type: ignore[attr-defined]
        result,
        subtasks,
        switches[0],
        switches[1],
        trial.run,
        trial.finished,
    )


def format_report(report: AdlReport) -> str:
    """Outcome, time, collisions and mode switches, then one line per subtask attempt."""
    lines = [f"ADL task, Std-Map, {report.severity} sip/puff user, seed {report.seed}:"]
    r = report.result
    if r is None:
        lines.append("  no result: the task monitor did not start")
    else:
        hits = ", ".join(f"{k} {v}" for k, v in sorted(r.collisions.items())) or "none"
        lines += [
            f"  outcome: {r.outcome.value} ({r.reason or 'still running'})",
            f"  time: {r.elapsed:.1f} s",
            f"  collisions: {r.total_collisions} ({hits}), {r.total_contact_time:.2f} s in contact",
        ]
    lines.append(
        f"  mode switches: {report.intended_switches} intended, "
        f"{report.unintended_switches} unintended"
    )
    for s in report.subtasks:
        again = f" (attempt {s.attempt})" if s.attempt > 1 else ""
        state = "done" if s.reached else "not done"
        lines.append(
            f"    {s.subtask!s:<15}{again} {state:<8} {s.time_s:6.1f} s   "
            f"switches {s.intended_switches} intended, {s.unintended_switches} unintended"
        )
    if report.exit_code != EXIT_OK:
        lines.append(f"  run failed: {report.run.reason}")
    return "\n".join(lines)


def main(
    path: str | Path = PIPELINE,
    *,
    severity: str | None = None,
    seed: int | None = None,
    time_limit: float | None = None,
    record: str | Path | None = None,
) -> int:
    """Load, run and print; the exit code of the `adl` subcommand."""
    try:
        cfg = load(path, severity=severity, seed=seed, time_limit=time_limit)
    except ConfigurationError as exc:
        print(f"assistio-sims adl: {exc}", file=sys.stderr)
        return 1
    report = run(cfg, record=record)
    print(format_report(report))
    return report.exit_code
