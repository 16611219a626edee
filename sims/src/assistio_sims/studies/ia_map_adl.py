"""The `ia-map-adl` study: the ADL task under Std-Map, IA-Map and their +Safety variants.

The interface-aware paper's ADL comparison (section V-B, Figs. 8-9) re-run on simulated
sip/puff users. Each user (severity x seed) first does a simulated collection session
and gets their own interface-aware model (cached by user and training settings in
`out_dir/models`, so re-runs skip the training); then each condition is one ordinary
run of a variant of the study's pipeline with the same user seed:

- IA conditions insert `interface-aware-map` (that user's model) after `threshold-map`;
- Safety conditions insert `potential-field-safety` (the world's scene, and the
  study's `[study.safety]` options) after `modal-control`.

Trials run on the pipeline's clock; with `[pipeline] clock = "simulated"` a trial is
reproducible and several (`jobs`) run at once in worker processes, with the same
results as one after the other.

The per-condition table (success rate, completion time, collisions, mode switches,
unintended mode switches) is printed and saved with the per-trial CSV and the plots.
"""

from __future__ import annotations

import argparse
import copy
import csv
import dataclasses
import hashlib
import json
import multiprocessing
import os
import statistics
import sys
import time
from collections.abc import Iterator, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from enum import StrEnum
from pathlib import Path
from typing import Annotated, Any

import numpy as np
from pydantic import Field, ValidationError, field_validator

from assistio import config, registry
from assistio.config import PipelineConfig
from assistio.errors import ConfigurationError
from assistio.pipeline import check_chain
from assistio.plugin import PluginConfig
from assistio.status import StatusLine
from assistio.study import Study
from assistio.usermodel import modelfile
from assistio.usermodel.dataset import Collection
from assistio.usermodel.hyperparameters import TRAINING_REVISION, TrainingConfig
from assistio_sims import adl_run
from assistio_sims.operators.sip_puff import Severity
from assistio_sims.world import WorldSim

IA_FILTER = "interface-aware-map"
SAFETY_FILTER = "potential-field-safety"
_AFTER = {IA_FILTER: "threshold-map", SAFETY_FILTER: "modal-control"}


class Condition(StrEnum):
    """The paper's four conditions: a map, with or without the safety assistance."""

    STD_MAP = "std-map"
    IA_MAP = "ia-map"
    STD_MAP_SAFETY = "std-map+safety"
    IA_MAP_SAFETY = "ia-map+safety"

    @property
    def interface_aware(self) -> bool:
        return self.value.startswith("ia-map")

    @property
    def safety(self) -> bool:
        return self.value.endswith("+safety")

    @property
    def label(self) -> str:
        """As the paper writes it: 'IA-Map+Safety'."""
        return self.value.replace("std-map", "Std-Map").replace("ia-map", "IA-Map").replace(
            "safety", "Safety"
        )


class IaMapAdlConfig(PluginConfig):
    #: Users are every severity with every seed.
    severities: tuple[Severity, ...] = (Severity.MILD, Severity.MODERATE)
    seeds: tuple[int, ...] = (0, 1, 2, 3, 4)
    conditions: Annotated[tuple[Condition, ...], Field(min_length=1)] = tuple(Condition)
    #: Task time limit (s) of every trial; default: the pipeline's `adl-task` time_limit.
    time_limit: Annotated[float, Field(gt=0)] | None = None
    #: Results and cached models; relative paths are relative to the study file.
    out_dir: str = "results/ia-map-adl"
    #: The simulated collection session: prompt sets of three (paper: 32) and practice.
    collection_sets: Annotated[int, Field(ge=1)] = 32
    familiarisation_s: Annotated[float, Field(ge=0)] = 30.0
    #: Training overrides (None: `TrainingConfig`'s defaults, the paper's network).
    epochs: Annotated[int, Field(ge=1)] | None = None
    round_epochs: Annotated[int, Field(ge=0)] | None = None
    hidden: Annotated[int, Field(ge=1)] | None = None
    layers: Annotated[int, Field(ge=1)] | None = None
    #: Options of the Safety conditions' `potential-field-safety` (besides its scene).
    safety: dict[str, Any] = Field(default_factory=dict)
    #: Trials run at once, each in its own process (a simulated clock keeps them exact).
    jobs: Annotated[int, Field(ge=1)] = 1

    @field_validator("safety")
    @classmethod
    def _safety_options(cls, value: dict[str, Any]) -> dict[str, Any]:
        """The filter's own options, checked here so an error names [study.safety]."""
        from assistio.filters.potential_field import PotentialFieldConfig

        if "scene" in value or "plugin" in value:
            raise ValueError("the Safety filter and its scene are the study's: leave out "
                             "'plugin' and 'scene'")  # fmt: skip
        try:
            PotentialFieldConfig.model_validate({"scene": "empty", **value})
        except ValidationError as exc:
            problem = exc.errors()[0]
            where = ".".join(str(part) for part in problem["loc"])
            raise ValueError(f"{where}: {problem['msg']}") from None
        return value


@dataclass(frozen=True, slots=True)
class Trial:
    """One user's trial under one condition: what the table and the plots are made of."""

    condition: Condition
    severity: str
    seed: int
    outcome: str
    time_s: float
    collisions: int
    mode_switches: int
    unintended_switches: int

    @property
    def success(self) -> bool:
        return self.outcome == "success"

    @property
    def user(self) -> str:
        return f"{self.severity}-{self.seed}"


# --- the pipeline variants -------------------------------------------------------------


def _insert_after(filters: list[Any], after: str, table: dict[str, Any], path: Path) -> None:
    names = [registry.normalise(str(f.get("plugin", ""))) for f in filters]
    if after not in names:
        raise ConfigurationError(f"{path}: [[filters]]: needs a {after!r} filter to put "
                                 f"{table['plugin']!r} after")  # fmt: skip
    filters.insert(names.index(after) + 1, table)


def variant_tables(
    pipeline: PipelineConfig,
    condition: Condition,
    model: Path | None,
    scene: str,
    safety: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """The study's tables with the condition's filters inserted (the base is Std-Map)."""
    raw = copy.deepcopy(dict(pipeline.raw))
    raw.pop("study", None)
    filters: list[Any] = raw.setdefault("filters", [])
    present = {registry.normalise(str(f.get("plugin", ""))) for f in filters}
    for name in (IA_FILTER, SAFETY_FILTER):
        if name in present:
            raise ConfigurationError(f"{pipeline.path}: [[filters]]: the study pipeline is the "
                                     f"Std-Map condition; remove {name!r}")  # fmt: skip
    if condition.interface_aware:
        # A placeholder keeps `check` possible before any model is trained.
        target = str(model.resolve()) if model is not None else "user-model.safetensors"
        _insert_after(filters, _AFTER[IA_FILTER], {"plugin": IA_FILTER, "model": target},
                      pipeline.path)  # fmt: skip
    if condition.safety:
        table = {**(safety or {}), "plugin": SAFETY_FILTER, "scene": scene}
        _insert_after(filters, _AFTER[SAFETY_FILTER], table, pipeline.path)
    return raw


def world_scene(pipeline: PipelineConfig) -> str:
    """The scene the world simulates: the objects the Safety condition repels from."""
    worlds = [s for s in pipeline.sims if issubclass(s.cls, WorldSim)]
    if len(worlds) != 1:
        raise ConfigurationError(f"{pipeline.path}: the study needs exactly one world simulator")
    return str(worlds[0].options.scene)  # type: ignore[attr-defined]


def build_variant(
    pipeline: PipelineConfig,
    condition: Condition,
    *,
    severity: str,
    seed: int,
    time_limit: float | None,
    model: Path | None = None,
    safety: Mapping[str, Any] | None = None,
) -> PipelineConfig:
    """One trial's pipeline, validated and chain-checked like `assistio check` does."""
    raw = variant_tables(pipeline, condition, model, world_scene(pipeline), safety)
    raw = adl_run.overridden(pipeline, raw, severity=severity, seed=seed, time_limit=time_limit)
    cfg = config.variant(pipeline, raw)
    check_chain(cfg)
    return cfg


# --- the users' models -----------------------------------------------------------------


def _training_overrides(options: IaMapAdlConfig) -> dict[str, int]:
    keys = ("epochs", "round_epochs", "hidden", "layers")
    return {k: getattr(options, k) for k in keys if getattr(options, k) is not None}


def training_config(seed: int, options: IaMapAdlConfig) -> TrainingConfig:
    """The user's training settings: the defaults (all data trains, none is held out)
    with the study's overrides."""
    return dataclasses.replace(TrainingConfig(), holdout=0.0, seed=seed,
                               **_training_overrides(options))  # fmt: skip


def collection_session(severity: str, seed: int, options: IaMapAdlConfig) -> Collection:
    """The user's simulated collection session (session 0): what their model learns from."""
    from assistio.collection import TaskSettings
    from assistio_sims.operators.collection_user import simulated_session

    settings = TaskSettings(sets=options.collection_sets,
                            familiarisation_s=options.familiarisation_s)  # fmt: skip
    return simulated_session(severity, seed, 0, settings)


def model_path(
    out_dir: Path, severity: str, seed: int, options: IaMapAdlConfig, session: Collection
) -> Path:
    """The cached model of one user. Its name carries a digest of the whole training
    configuration (defaults included, so a new default retrains), of the training code's
    revision and of the session itself, so a change to the simulated person (their
    signal or their labels) trains a new model instead of reusing a stale one."""
    settings = {"format": modelfile.VERSION, "revision": TRAINING_REVISION,
                "training": dataclasses.asdict(training_config(seed, options))}  # fmt: skip
    digest = hashlib.sha256(json.dumps(settings, sort_keys=True).encode())
    for array in (session.t, session.pressure, session.intended, session.prompt, session.phase):
        digest.update(np.ascontiguousarray(array).tobytes())
    return out_dir / "models" / f"{severity}-seed{seed}-{digest.hexdigest()[:8]}.safetensors"


def train_user(session: Collection, seed: int, options: IaMapAdlConfig, path: Path) -> Path:
    """Train the user's model on their collection session and save it at `path`."""
    from assistio.usermodel.training import train

    result = train(session, training_config(seed, options))
    path.parent.mkdir(parents=True, exist_ok=True)
    return modelfile.save(path, result.model)


# --- results ---------------------------------------------------------------------------


def trial_of(condition: Condition, report: adl_run.AdlReport) -> Trial:
    """The metrics of one run; a run without a verdict counts as an 'error' outcome."""
    r = report.result
    return Trial(
        condition=condition,
        severity=report.severity,
        seed=report.seed,
        outcome=r.outcome.value if r is not None and report.exit_code == 0 else "error",
        time_s=r.elapsed if r is not None else float("nan"),
        collisions=r.total_collisions if r is not None else 0,
        mode_switches=report.intended_switches + report.unintended_switches,
        unintended_switches=report.unintended_switches,
    )


def _mean_sd(values: Sequence[float]) -> tuple[float, float]:
    if not values:
        return float("nan"), float("nan")
    sd = statistics.stdev(values) if len(values) > 1 else 0.0
    return statistics.fmean(values), sd


@dataclass(frozen=True, slots=True)
class Summary:
    """One condition's row: completion time is over the successful trials only."""

    condition: Condition
    trials: int
    success_rate: float
    time: tuple[float, float]
    collisions: tuple[float, float]
    mode_switches: tuple[float, float]
    unintended_switches: tuple[float, float]


def summarise(trials: Sequence[Trial]) -> list[Summary]:
    """Per condition, in the order the conditions first appear."""
    rows = []
    for condition in dict.fromkeys(t.condition for t in trials):
        group = [t for t in trials if t.condition is condition]
        rows.append(Summary(
            condition, len(group), sum(t.success for t in group) / len(group),
            _mean_sd([t.time_s for t in group if t.success]),
            _mean_sd([t.collisions for t in group]),
            _mean_sd([t.mode_switches for t in group]),
            _mean_sd([t.unintended_switches for t in group]),
        ))  # fmt: skip
    return rows


def _pm(value: tuple[float, float], digits: int = 1) -> str:
    mean, sd = value
    return "-" if mean != mean else f"{mean:.{digits}f} ± {sd:.{digits}f}"


_COLUMNS = ("condition", "trials", "success", "time (s)", "collisions", "mode switches",
            "unintended")  # fmt: skip


def format_table(trials: Sequence[Trial]) -> str:
    """The per-condition table (mean ± sd over users) as the study prints it."""
    body = [(s.condition.label, str(s.trials), f"{100 * s.success_rate:.0f} %", _pm(s.time),
             _pm(s.collisions), _pm(s.mode_switches), _pm(s.unintended_switches))
            for s in summarise(trials)]  # fmt: skip
    widths = [max(len(r[i]) for r in [_COLUMNS, *body]) for i in range(len(_COLUMNS))]
    lines = ["  ".join(c.ljust(w) for c, w in zip(row, widths, strict=True)).rstrip()
             for row in [_COLUMNS, *body]]  # fmt: skip
    lines.insert(1, "-" * len(lines[0]))
    users = len({t.user for t in trials})
    lines.append(f"({users} simulated user{'s' if users != 1 else ''}; mean ± sd over trials; "
                 "time over successful trials only)")  # fmt: skip
    return "\n".join(lines)


def write_csv(trials: Sequence[Trial], path: Path) -> Path:
    """One row per trial, for any later analysis."""
    fields = [f.name for f in dataclasses.fields(Trial)]
    with path.open("w", newline="", encoding="utf-8") as fh:
        writer = csv.DictWriter(fh, fieldnames=fields)
        writer.writeheader()
        for t in trials:
            writer.writerow({**dataclasses.asdict(t), "condition": t.condition.value})
    return path


def write_summary_csv(trials: Sequence[Trial], path: Path) -> Path:
    """One row per condition: the printed table's numbers, unrounded."""
    header = ["condition", "trials", "success_rate", "time_mean", "time_sd", "collisions_mean",
              "collisions_sd", "mode_switches_mean", "mode_switches_sd",
              "unintended_switches_mean", "unintended_switches_sd"]  # fmt: skip
    with path.open("w", newline="", encoding="utf-8") as fh:
        writer = csv.writer(fh)
        writer.writerow(header)
        for s in summarise(trials):
            writer.writerow([s.condition.value, s.trials, s.success_rate, *s.time, *s.collisions,
                             *s.mode_switches, *s.unintended_switches])  # fmt: skip
    return path


def plot(trials: Sequence[Trial], out_dir: Path) -> list[Path]:
    """Fig. 8 (collisions per condition, one marker per user), Fig. 9 (time per trial,
    o = success, x = failure) and the mode switches per condition, as PNG files."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    conditions = list(dict.fromkeys(t.condition for t in trials))
    users = list(dict.fromkeys(t.user for t in trials))
    colours = {u: plt.get_cmap("tab10")(i % 10) for i, u in enumerate(users)}
    x = range(len(conditions))
    labels = [c.label for c in conditions]
    paths = []

    fig, ax = plt.subplots(figsize=(6, 4))
    ax.bar(x, [statistics.fmean(t.collisions for t in trials if t.condition is c)
               for c in conditions], color="lightgrey", edgecolor="black")  # fmt: skip
    for i, c in enumerate(conditions):
        for t in (t for t in trials if t.condition is c):
            ax.plot(i, t.collisions, "o", color=colours[t.user], ms=5)
    ax.set(xticks=list(x), xticklabels=labels, ylabel="collisions per trial",
           title="Collisions per condition (Fig. 8)")  # fmt: skip
    paths.append(_save(fig, out_dir / "fig8-collisions.png"))

    fig, ax = plt.subplots(figsize=(7, 4))
    width = 0.8 / max(1, len(users))
    for j, u in enumerate(users):
        for i, c in enumerate(conditions):
            for t in (t for t in trials if t.condition is c and t.user == u):
                ax.plot(i - 0.4 + (j + 0.5) * width, t.time_s, "o" if t.success else "x",
                        color=colours[u], ms=6, mfc="none" if t.success else None,
                        label=u if i == 0 else None)  # fmt: skip
    ax.legend(fontsize="small", ncols=max(1, len(users) // 5))
    ax.set(xticks=list(x), xticklabels=labels, ylabel="trial time (s)",
           title="Time and success per trial (Fig. 9: o success, x failure)")  # fmt: skip
    paths.append(_save(fig, out_dir / "fig9-time-success.png"))

    fig, ax = plt.subplots(figsize=(6, 4))
    summaries = summarise(trials)
    offsets = (-0.2, 0.2)
    for k, (key, name) in enumerate((("mode_switches", "all"), ("unintended_switches",
                                                                  "unintended"))):  # fmt: skip
        means = [getattr(s, key)[0] for s in summaries]
        sds = [getattr(s, key)[1] for s in summaries]
        ax.bar([i + offsets[k] for i in x], means, 0.4, yerr=sds, capsize=3, label=name)
    ax.set(xticks=list(x), xticklabels=labels, ylabel="mode switches per trial",
           title="Mode switches per condition")  # fmt: skip
    ax.legend()
    paths.append(_save(fig, out_dir / "mode-switches.png"))
    return paths


def _save(fig: Any, path: Path) -> Path:
    import matplotlib.pyplot as plt

    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def save(trials: Sequence[Trial], out_dir: Path) -> list[Path]:
    """The table as printed, both CSVs and the plots, in `out_dir`."""
    out_dir.mkdir(parents=True, exist_ok=True)
    table = out_dir / "table.txt"
    table.write_text(format_table(trials) + "\n", encoding="utf-8")
    return [table, write_csv(trials, out_dir / "trials.csv"),
            write_summary_csv(trials, out_dir / "summary.csv"), *plot(trials, out_dir)]  # fmt: skip


# --- the study -------------------------------------------------------------------------


class IaMapAdl(Study):
    """Every user under every condition; models are trained per user before their trials."""

    Config = IaMapAdlConfig

    @property
    def options(self) -> IaMapAdlConfig:
        return self.config  # type: ignore[return-value]

    def users(self) -> list[tuple[str, int]]:
        return [(str(s), seed) for s in self.options.severities for seed in self.options.seeds]

    def out_dir(self, pipeline: PipelineConfig) -> Path:
        out = Path(self.options.out_dir)
        return out if out.is_absolute() else Path(os.path.normpath(pipeline.base_dir / out))

    def check(self, pipeline: PipelineConfig) -> Sequence[str]:
        """Every condition's pipeline validates and chains (IA with a placeholder model)."""
        lines = []
        severity, seed = self.users()[0] if self.users() else ("mild", 0)
        for condition in self.options.conditions:
            cfg = build_variant(pipeline, condition, severity=severity, seed=seed,
                                time_limit=self.options.time_limit,
                                safety=self.options.safety)  # fmt: skip
            lines.append(f"{condition.label}: " + " -> ".join(f.plugin for f in cfg.filters))
        lines.append(f"{len(self.users())} users x {len(self.options.conditions)} conditions; "
                     f"results in {self.out_dir(pipeline)}")  # fmt: skip
        return lines

    def run(self, pipeline: PipelineConfig, *, args: argparse.Namespace) -> int:
        """Train, run every trial, print and save the table; 1 if any run failed."""
        options, out_dir = self.options, self.out_dir(pipeline)
        quiet = bool(getattr(args, "quiet", False))
        record = getattr(args, "record", None)
        self.check(pipeline)  # fail on a bad variant before any training
        users = self.users()
        print(f"ia-map-adl: {len(users)} users x {len(options.conditions)} conditions "
              f"({', '.join(c.label for c in options.conditions)})", flush=True)  # fmt: skip
        models = self._models(out_dir) if any(c.interface_aware for c in options.conditions) else {}
        jobs = [
            TrialJob(
                pipeline=str(pipeline.path), tables=dict(pipeline.raw), condition=condition,
                severity=severity, seed=seed,
                time_limit=getattr(args, "duration", None) or options.time_limit,
                model=str(models[severity, seed]) if condition.interface_aware else None,
                safety=dict(options.safety),
                record=str(Path(record) / f"{condition.value}-{severity}-{seed}.mcap")
                if record is not None else None,
            )
            for severity, seed in users
            for condition in options.conditions
        ]  # fmt: skip
        outcomes = run_trials(jobs, options.jobs, quiet=quiet)
        trials = [outcome.trial for outcome in outcomes]
        print(format_table(trials))
        for path in save(trials, out_dir):
            print(f"saved: {path}")
        return 1 if any(outcome.failed for outcome in outcomes) else 0

    def _models(self, out_dir: Path) -> dict[tuple[str, int], Path]:
        """Every user's model, trained unless cached, `jobs` users at a time."""
        models, missing = {}, []
        for severity, seed in self.users():
            session = collection_session(severity, seed, self.options)
            model = model_path(out_dir, severity, seed, self.options, session)
            if model.exists():
                print(f"  {severity} seed {seed}: model {model} (cached)", flush=True)
            else:
                missing.append((severity, seed, model))
            models[severity, seed] = model
        for (severity, seed, model), seconds in zip(
            missing, _map(train_missing, missing, self.options, self.options.jobs), strict=True
        ):
            print(f"  {severity} seed {seed}: trained {model} in {seconds:.0f} s", flush=True)
        return models


def train_missing(user: tuple[str, int, Path], options: IaMapAdlConfig) -> float:
    """Train one user's model from their session (rebuilt here: workers get plain values)."""
    severity, seed, path = user
    started = time.perf_counter()
    train_user(collection_session(severity, seed, options), seed, options, path)
    return time.perf_counter() - started


def _map(function: Any, items: Sequence[Any], options: Any, workers: int) -> Iterator[Any]:
    """`function(item, options)` for each item, in order, `workers` processes at a time."""
    if workers <= 1 or len(items) <= 1:
        yield from (function(item, options) for item in items)
        return
    # Fresh interpreters: the parent has torch (training) and threads; forking those is unsafe.
    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=workers, mp_context=context) as pool:
        futures = [pool.submit(function, item, options) for item in items]
        yield from (future.result() for future in futures)


# --- running trials --------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class TrialJob:
    """Everything one trial needs, as plain values a worker process can rebuild it from."""

    pipeline: str  # the study file: where relative paths start
    tables: dict[str, Any]  # its parsed TOML
    condition: Condition
    severity: str
    seed: int
    time_limit: float | None
    model: str | None
    safety: dict[str, Any]
    record: str | None


@dataclass(frozen=True, slots=True)
class TrialOutcome:
    trial: Trial
    failed: bool
    reason: str


def run_job(job: TrialJob, *, quiet: bool = True) -> TrialOutcome:
    """One trial: the study's pipeline variant for this user and condition, run to its end."""
    pipeline = config.build(job.tables, Path(job.pipeline))
    cfg = build_variant(pipeline, job.condition, severity=job.severity, seed=job.seed,
                        time_limit=job.time_limit,
                        model=Path(job.model) if job.model is not None else None,
                        safety=job.safety)  # fmt: skip
    if job.record is not None:
        Path(job.record).parent.mkdir(parents=True, exist_ok=True)
    status = StatusLine(enabled=False if quiet else None)
    report = adl_run.run(cfg, record=job.record, status=status)
    return TrialOutcome(trial_of(job.condition, report), report.exit_code != 0, report.run.reason)


def run_trials(jobs: Sequence[TrialJob], workers: int, *, quiet: bool) -> list[TrialOutcome]:
    """Every job, `workers` at a time; printed as each ends, returned in the jobs' order."""
    if workers <= 1 or len(jobs) <= 1:
        return [_report(job, run_job(job, quiet=quiet)) for job in jobs]
    outcomes = _map(_run_quietly, jobs, None, workers)
    return [_report(job, outcome) for job, outcome in zip(jobs, outcomes, strict=True)]


def _run_quietly(job: TrialJob, _: None) -> TrialOutcome:
    return run_job(job)


def _report(job: TrialJob, outcome: TrialOutcome) -> TrialOutcome:
    trial = outcome.trial
    if outcome.failed:
        print(f"    {job.condition.label} {trial.user}: run failed: {outcome.reason}",
              file=sys.stderr, flush=True)  # fmt: skip
    print(f"    {job.condition.label} {trial.user}: {trial.outcome}, {trial.time_s:.1f} s, "
          f"{trial.collisions} collisions, {trial.mode_switches} mode switches "
          f"({trial.unintended_switches} unintended)", flush=True)  # fmt: skip
    return outcome
