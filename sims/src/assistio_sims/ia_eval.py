"""`assistio-sims ia-eval`: the interface-aware map evaluated on simulated users (issue 4).

Each simulated person (severity, seed) does the collection task twice; a model is trained
on the first session and both maps are scored on the whole second one, with Algorithm 1
fed its own previous commands (`usermodel.evaluation`). The table is the paper's Fig. 7
and Table II per person; the verdict checks the paper's claims: the interface-aware map
beats the standard map for every person, and on average wrong-confident <= 1 % and
correct-confident >= 90 % (averaged over actions as in Table II, then over people).

With `protocol="paper"` the models are trained and Table II is scored as the paper did
(`TrainingConfig.as_in_paper`, each test window given its intended previous action), and
the same models are also run fed their own commands, so the report shows both: the
paper's numbers, and what its model would do as deployed.

People are independent, so `jobs` > 1 trains several at once, each in a worker of
`studies.pool`. Each trains on one thread, the default model's setting
(`TrainingConfig.threads`: more threads only spin against each other on a busy machine).
SIGINT or SIGTERM stops every worker; the table of the people who finished is printed and
`Stopped` raised (`assistio-sims` then exits 130 / 143 with one line).
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from assistio.collection import TaskSettings
from assistio.study import Stopped, stop_on_signals
from assistio.usermodel.dataset import build_windows
from assistio.usermodel.evaluation import Evaluation, evaluate, plot
from assistio_sims.operators.collection_user import simulated_session
from assistio_sims.studies import pool

SEVERITIES = ("mild", "moderate", "severe")
#: How models are trained and scored: ours (fed back, as deployed) or the paper's.
PROTOCOLS = ("deployment", "paper")
#: The paper's Table II (8 participants, % of each action's predictions): correct-
#: confident, correct-uncertain, wrong-confident, wrong-uncertain, per action.
PAPER_TABLE_II = {
    "hard-puff": (98.1, 0.0, 0.0, 1.9),
    "soft-puff": (99.8, 0.1, 0.0, 0.1),
    "soft-sip": (99.8, 0.1, 0.0, 0.1),
    "hard-sip": (97.8, 0.0, 0.0, 2.2),
}
WRONG_CONFIDENT_MAX = 1.0  # %
CORRECT_CONFIDENT_MIN = 90.0  # %
#: --quick: a short session and a small, briefly trained model; checks the plumbing only.
QUICK_SETTINGS = TaskSettings(sets=8, familiarisation_s=0.0, break_s=5.0)
QUICK_MODEL = {"hidden": 16, "layers": 1, "epochs": 2, "round_epochs": 1}


@dataclass(frozen=True)
class PersonResult:
    severity: str
    seed: int
    evaluation: Evaluation
    epochs: int
    train_seconds: float
    #: The same model fed its own commands, where `evaluation` is the paper's protocol.
    deployed: Evaluation | None = None


def evaluate_person(severity: str, seed: int, settings: TaskSettings,
                    model: dict[str, float | int],
                    protocol: str = "deployment") -> PersonResult:  # fmt: skip
    """Train on session 0 of this person, evaluate on session 1 (see `PROTOCOLS`)."""
    from assistio.usermodel.runtime import UserModel
    from assistio.usermodel.training import TrainingConfig, train

    _check_protocol(protocol)
    paper = protocol == "paper"
    training = simulated_session(severity, seed, 0, settings)
    testing = simulated_session(severity, seed, 1, settings)
    base = TrainingConfig.as_in_paper() if paper else TrainingConfig()
    result = train(training, dataclasses.replace(base, holdout=0.0, seed=seed, **model))
    user_model, windows = UserModel(result.model), build_windows(testing)
    deployed = evaluate(user_model, windows)
    if not paper:
        return PersonResult(severity, seed, deployed, result.epochs, result.seconds)
    evaluation = evaluate(user_model, windows, previous=windows.previous)
    return PersonResult(severity, seed, evaluation, result.epochs, result.seconds, deployed)


#: One person's `evaluate_person` arguments, as a worker is handed them.
_Job = tuple[str, int, TaskSettings, dict[str, float | int], str]


def _evaluate_job(job: _Job) -> PersonResult:
    return evaluate_person(*job)


def _evaluate_all(jobs: Sequence[_Job], workers: int) -> list[PersonResult]:
    """Every person, in the jobs' order, each reported as they finish; with `workers` > 1
    that many at once, in workers. Stopped by a signal: the table of those who finished,
    then `Stopped` saying how many."""
    done: dict[int, PersonResult] = {}

    def finished(index: int, result: PersonResult) -> None:
        done[index] = result
        e = result.evaluation
        print(f"  {result.severity} seed {result.seed}: std {100 * e.standard:.1f} %, "
              f"IA {100 * e.interface_aware:.1f} %, trained in {result.train_seconds:.0f} s",
              flush=True)  # fmt: skip

    try:
        with stop_on_signals():  # the pool's own handlers take over while it runs
            if workers > 1:
                return pool.run_all(_evaluate_job, jobs, workers, on_result=finished)
            for index, job in enumerate(jobs):
                finished(index, _evaluate_job(job))
            return [done[i] for i in range(len(jobs))]
    except Stopped as stop:
        partial = [done[i] for i in sorted(done)]
        print(format_report(partial) if partial else "no user finished", flush=True)
        raise Stopped(stop.signum, f"{len(partial)} of {len(jobs)} users finished") from None


def _check_protocol(protocol: str) -> None:
    if protocol not in PROTOCOLS:
        raise ValueError(f"unknown protocol {protocol!r} (known: {', '.join(PROTOCOLS)})")


def verdict(results: Sequence[PersonResult]) -> list[tuple[bool, str]]:
    """The Must-show criteria, each with whether it holds."""
    better = [r.evaluation.interface_aware > r.evaluation.standard for r in results]
    wc = float(np.mean([r.evaluation.wrong_confident for r in results]))
    cc = float(np.mean([r.evaluation.correct_confident for r in results]))
    return [
        (all(better), f"IA map more accurate than the standard map for every user "
                      f"({sum(better)}/{len(better)})"),
        (wc <= WRONG_CONFIDENT_MAX, f"wrong-confident on average {wc:.2f} % <= 1 %"),
        (cc >= CORRECT_CONFIDENT_MIN, f"correct-confident on average {cc:.1f} % >= 90 %"),
    ]  # fmt: skip


def format_report(results: Sequence[PersonResult]) -> str:
    """One row per person, averages per severity and overall, then the verdict."""
    header = (f"{'severity':<9} {'seed':>4} {'std acc':>8} {'IA acc':>7} {'corr-conf':>9} "
              f"{'wrong-conf':>10} {'(wrong-way)':>11} {'(changed)':>9} {'wrong-unc':>9} "
              f"{'epochs':>6} {'train s':>7}")  # fmt: skip

    def row(name: str, seed: str, group: Sequence[PersonResult]) -> str:
        e = [r.evaluation for r in group]
        return (
            f"{name:<9} {seed:>4} {100 * np.mean([x.standard for x in e]):7.1f}% "
            f"{100 * np.mean([x.interface_aware for x in e]):6.1f}% "
            f"{np.mean([x.correct_confident for x in e]):8.1f}% "
            f"{np.mean([x.wrong_confident for x in e]):9.2f}% "
            f"{np.mean([x.wrong_confident_wrong_way for x in e]):10.2f}% "
            f"{np.mean([x.wrong_confident_changed for x in e]):8.2f}% "
            f"{np.mean([x.wrong_uncertain for x in e]):8.1f}% "
            f"{np.mean([r.epochs for r in group]):6.0f} "
            f"{np.mean([r.train_seconds for r in group]):7.0f}"
        )

    lines = [header]
    lines += [row(r.severity, str(r.seed), [r]) for r in results]
    lines.append("-" * len(header))
    for severity in dict.fromkeys(r.severity for r in results):
        lines.append(row(severity, "mean", [r for r in results if r.severity == severity]))
    lines.append(row("all", "mean", results))
    lines.append("(accuracies over every window of the test session; the confidence columns are")
    lines.append(" Table II's, averaged over the four prompted actions; '(wrong-way)' is the")
    lines.append(" part of wrong-conf on hard pulses blown the wrong way, like the other action;")
    lines.append(" '(changed)' the part where the filter replaced the measured action by the wrong")
    lines.append(" one: in the rest the robot got what the standard map would have sent)")
    cc, _, wc, wu = np.mean(list(PAPER_TABLE_II.values()), axis=0)
    lines.append(f"paper (Table II, 8 participants, scored with the intended previous action): "
                 f"corr-conf {cc:.1f}%, wrong-conf {wc:.2f}%, wrong-unc {wu:.1f}%")  # fmt: skip
    deployed = [r for r in results if r.deployed is not None]
    if deployed:
        lines.append("(paper protocol: trained and scored as the paper did, each test window "
                     "given its intended previous action)")  # fmt: skip
    for ok, text in verdict(results):
        lines.append(f"{'PASS' if ok else 'FAIL'}  {text}")
    if deployed:
        lines += ["", "the same models fed their own commands, as the filter runs them:"]
        lines += _deployed_summary(deployed)
    return "\n".join(lines)


def _deployed_summary(results: Sequence[PersonResult]) -> list[str]:
    """Per severity: both maps' accuracy and Table II of the models fed back their commands."""
    lines = [f"{'severity':<9} {'std acc':>8} {'IA acc':>7} {'IA>std':>7} {'corr-conf':>9} "
             f"{'wrong-conf':>10}"]  # fmt: skip
    groups = {s: [r for r in results if r.severity == s] for s in dict.fromkeys(
        r.severity for r in results)}  # fmt: skip
    for name, group in [*groups.items(), ("all", list(results))]:
        e = [r.deployed for r in group if r.deployed is not None]
        better = sum(x.interface_aware > x.standard for x in e)
        lines.append(
            f"{name:<9} {100 * np.mean([x.standard for x in e]):7.1f}% "
            f"{100 * np.mean([x.interface_aware for x in e]):6.1f}% {better:>3}/{len(e):<3} "
            f"{np.mean([x.correct_confident for x in e]):8.1f}% "
            f"{np.mean([x.wrong_confident for x in e]):9.2f}%"
        )
    return lines


def main(severities: Sequence[str] = SEVERITIES, seeds: int | Sequence[int] = 5, *,
         epochs: int | None = None,
         quick: bool = False, jobs: int = 1, plot_path: str | Path | None = None,
         check: bool = False, protocol: str = "deployment") -> int:  # fmt: skip
    """Run the study and print the report; with `check`, exit 1 unless every criterion holds.

    `seeds` is how many people per severity (seeds 0..n-1), or which seeds; `protocol`
    one of `PROTOCOLS`.
    """
    _check_protocol(protocol)
    settings = QUICK_SETTINGS if quick else TaskSettings(familiarisation_s=30.0)
    model: dict[str, float | int] = dict(QUICK_MODEL) if quick else {}
    if epochs is not None:
        model["epochs"] = epochs
    chosen = list(range(seeds)) if isinstance(seeds, int) else list(seeds)
    people = [(s, seed) for s in severities for seed in chosen]
    started = time.perf_counter()
    print(f"ia-eval: {len(people)} simulated users ({', '.join(severities)} x seeds "
          f"{', '.join(map(str, chosen))}), "
          f"train on session 0, test on session 1{' (quick mode)' if quick else ''}"
          f"{', the paper protocol' if protocol == 'paper' else ''}",
          flush=True)  # fmt: skip
    results = _evaluate_all([(*person, settings, model, protocol) for person in people], jobs)
    print(format_report(results))
    print(f"total {time.perf_counter() - started:.0f} s")
    if plot_path is not None:
        labels = [(f"{r.severity}-{r.seed}", r.evaluation.standard,
                   r.evaluation.interface_aware) for r in results]  # fmt: skip
        print(f"plot: {plot(labels, plot_path, 'Simulated users: mapping accuracy')}")
    return 0 if not check or all(ok for ok, _ in verdict(results)) else 1
