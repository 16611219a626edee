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
Running, stopping and reporting the trials is `trials.TrialStudy`'s; this module holds
the study's conditions, users, models and metrics.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import statistics
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from enum import StrEnum
from pathlib import Path
from typing import Annotated, Any

import numpy as np
from pydantic import Field, ValidationError, field_validator

from assistio import config
from assistio.config import PipelineConfig
from assistio.plugin import PluginConfig
from assistio.status import StatusLine
from assistio.study import RunOptions
from assistio.usermodel import modelfile
from assistio.usermodel.dataset import Collection
from assistio.usermodel.hyperparameters import TRAINING_REVISION, TrainingConfig
from assistio_sims import adl_run
from assistio_sims.operators.sip_puff import Severity
from assistio_sims.studies import pool, results, variants
from assistio_sims.studies.trials import Outcome, TrialStudy, require_module
from assistio_sims.trial import sim_stage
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


def variant_tables(
    pipeline: PipelineConfig,
    condition: Condition,
    model: Path | None,
    scene: str,
    safety: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """The study's tables with the condition's filters inserted (the base is Std-Map)."""
    inserts = []
    if condition.interface_aware:
        # A placeholder keeps `check` possible before any model is trained.
        target = str(model.resolve()) if model is not None else "user-model.safetensors"
        inserts.append(variants.Insert(_AFTER[IA_FILTER], {"plugin": IA_FILTER, "model": target}))
    if condition.safety:
        table = {**(safety or {}), "plugin": SAFETY_FILTER, "scene": scene}
        inserts.append(variants.Insert(_AFTER[SAFETY_FILTER], table))
    return variants.tables(pipeline, inserts, absent=(IA_FILTER, SAFETY_FILTER),
                           control="Std-Map")  # fmt: skip


def world_scene(pipeline: PipelineConfig) -> str:
    """The scene the world simulates: the objects the Safety condition repels from."""
    return str(sim_stage(pipeline, WorldSim, "world").options.scene)  # type: ignore[attr-defined]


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
    return variants.build(pipeline, raw)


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


def train_missing(user: tuple[str, int, Path, IaMapAdlConfig]) -> float:
    """Train one user's model from their session (rebuilt here: workers get plain values)."""
    severity, seed, path, options = user
    started = time.perf_counter()
    train_user(collection_session(severity, seed, options), seed, options, path)
    return time.perf_counter() - started


# --- results ---------------------------------------------------------------------------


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
    return [
        Summary(
            condition, len(group), sum(t.success for t in group) / len(group),
            results.mean_sd([t.time_s for t in group if t.success]),
            results.mean_sd([t.collisions for t in group]),
            results.mean_sd([t.mode_switches for t in group]),
            results.mean_sd([t.unintended_switches for t in group]),
        )
        for condition, group in results.groups(trials, lambda t: t.condition).items()
    ]  # fmt: skip


_COLUMNS = ("condition", "trials", "success", "time (s)", "collisions", "mode switches",
            "unintended")  # fmt: skip


def format_table(trials: Sequence[Trial]) -> str:
    """The per-condition table (mean ± sd over users) as the study prints it."""
    pm = results.pm
    rows = [(s.condition.label, str(s.trials), f"{100 * s.success_rate:.0f} %", pm(s.time),
             pm(s.collisions), pm(s.mode_switches), pm(s.unintended_switches))
            for s in summarise(trials)]  # fmt: skip
    users = len({t.user for t in trials})
    return results.table(_COLUMNS, rows, f"({users} simulated user{'s' if users != 1 else ''}; "
                         "mean ± sd over trials; time over successful trials only)")  # fmt: skip


def write_csv(trials: Sequence[Trial], path: Path) -> Path:
    """One row per trial, for any later analysis."""
    return results.write_records(trials, [f.name for f in dataclasses.fields(Trial)], path)


def write_summary_csv(trials: Sequence[Trial], path: Path) -> Path:
    """One row per condition: the printed table's numbers, unrounded."""
    header = ["condition", "trials", "success_rate", "time_mean", "time_sd", "collisions_mean",
              "collisions_sd", "mode_switches_mean", "mode_switches_sd",
              "unintended_switches_mean", "unintended_switches_sd"]  # fmt: skip
    rows = ([s.condition.value, s.trials, s.success_rate, *s.time, *s.collisions,
             *s.mode_switches, *s.unintended_switches] for s in summarise(trials))  # fmt: skip
    return results.write_rows(header, rows, path)


def plot(trials: Sequence[Trial], out_dir: Path) -> list[Path]:
    """Fig. 8 (collisions per condition, one marker per user), Fig. 9 (time per trial,
    o = success, x = failure) and the mode switches per condition, as PNG files."""
    plt = results.pyplot()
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
    paths.append(results.save_figure(fig, out_dir / "fig8-collisions.png"))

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
    paths.append(results.save_figure(fig, out_dir / "fig9-time-success.png"))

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
    paths.append(results.save_figure(fig, out_dir / "mode-switches.png"))
    return paths


def save(trials: Sequence[Trial], out_dir: Path) -> list[Path]:
    """The table as printed, both CSVs and the plots (where matplotlib is installed)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    table = out_dir / "table.txt"
    table.write_text(format_table(trials) + "\n", encoding="utf-8")
    plots = plot(trials, out_dir) if results.plots_missing() is None else []
    return [table, write_csv(trials, out_dir / "trials.csv"),
            write_summary_csv(trials, out_dir / "summary.csv"), *plots]  # fmt: skip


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


def run_job(job: TrialJob, *, quiet: bool = True) -> Outcome[Trial]:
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
    return Outcome(trial_of(job.condition, report), report.exit_code != 0, report.run.reason)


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


# --- the study -------------------------------------------------------------------------


class IaMapAdl(TrialStudy[TrialJob, Trial]):
    """Every user under every condition; models are trained per user before their trials."""

    Config = IaMapAdlConfig
    run_one = staticmethod(run_job)

    @property
    def options(self) -> IaMapAdlConfig:
        return self.config  # type: ignore[return-value]

    def users(self) -> list[tuple[str, int]]:
        return [(str(s), seed) for s in self.options.severities for seed in self.options.seeds]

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

    def prepare(self, pipeline: PipelineConfig, options: RunOptions) -> list[TrialJob]:
        """Check every variant, train the models that are missing; a job per trial."""
        study, out_dir = self.options, self.out_dir(pipeline)
        self.check(pipeline)  # fail on a bad variant before any training
        users = self.users()
        print(f"ia-map-adl: {len(users)} users x {len(study.conditions)} conditions "
              f"({', '.join(c.label for c in study.conditions)})", flush=True)  # fmt: skip
        missing = results.plots_missing()
        if missing is not None:
            print(f"ia-map-adl: {missing}", file=sys.stderr, flush=True)
        models = self._models(out_dir) if any(c.interface_aware for c in study.conditions) else {}
        return [
            TrialJob(
                pipeline=str(pipeline.path), tables=dict(pipeline.raw), condition=condition,
                severity=severity, seed=seed,
                time_limit=options.duration or study.time_limit,
                model=str(models[severity, seed]) if condition.interface_aware else None,
                safety=dict(study.safety),
                record=str(options.record / f"{condition.value}-{severity}-{seed}.mcap")
                if options.record is not None else None,
            )
            for severity, seed in users
            for condition in study.conditions
        ]  # fmt: skip

    def label(self, job: TrialJob) -> str:
        return f"{job.condition.label} {job.severity}-{job.seed}"

    def summary(self, record: Trial) -> str:
        return (f"{record.outcome}, {record.time_s:.1f} s, {record.collisions} collisions, "
                f"{record.mode_switches} mode switches ({record.unintended_switches} "
                "unintended)")  # fmt: skip

    def table(self, records: Sequence[Trial]) -> str:
        return format_table(records)

    def save(self, records: Sequence[Trial], out_dir: Path) -> list[Path]:
        return save(records, out_dir)

    def _models(self, out_dir: Path) -> dict[tuple[str, int], Path]:
        """Every user's model, trained unless cached, `jobs` users at a time."""
        models, missing = {}, []
        for severity, seed in self.users():
            session = collection_session(severity, seed, self.options)
            model = model_path(out_dir, severity, seed, self.options, session)
            if model.exists():
                print(f"  {severity} seed {seed}: model {model} (cached)", flush=True)
            else:
                missing.append((severity, seed, model, self.options))
            models[severity, seed] = model
        if missing:
            require_module("torch", "ia-map-adl: training the IA-Map users' models",
                           "pip install torch==2.13.0 (the CPU build; see the README)")  # fmt: skip

        def trained(index: int, seconds: float) -> None:
            severity, seed, model, _ = missing[index]
            print(f"  {severity} seed {seed}: trained {model} in {seconds:.0f} s", flush=True)

        pool.run_all(train_missing, missing, self.options.jobs, on_result=trained)
        return models
