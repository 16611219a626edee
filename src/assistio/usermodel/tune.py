"""Hyperparameter search with Ray Tune, as the paper did (section III-C); `assistio[tune]`.

Each trial trains on the collection's training split and is scored on its validation
split by the weighted accuracy A_w (the share of confident and correct predictions),
the quantity the paper maximised. Seeded: the same seed draws the same trials.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

from ray import tune
from ray.tune.search.basic_variant import BasicVariantGenerator

from assistio.usermodel.dataset import Collection
from assistio.usermodel.training import TrainingConfig, train

METRIC = "weighted_accuracy"


def default_space() -> dict[str, Any]:
    """A small space around Table I: hidden size, layers, learning rate, α and β."""
    return {
        "hidden": tune.choice([30, 60, 90]),
        "layers": tune.choice([2, 3]),
        "lr": tune.loguniform(5e-5, 1e-3),
        "alpha": tune.choice([0.5, 1.0, 2.0]),
        "beta": tune.choice([1.0, 2.0, 4.0]),
    }


@dataclass(frozen=True)
class SearchResult:
    best: TrainingConfig
    weighted_accuracy: float
    trials: list[dict[str, Any]]


def _trial(params: dict[str, Any], collection: Collection, base: TrainingConfig) -> dict[str, Any]:
    result = train(collection, replace(base, **params))
    scores = result.validation
    return {
        METRIC: scores.correct_confident,
        "wrong_confident": scores.wrong_confident,
        "accuracy": scores.accuracy,
        "epochs": result.epochs,
    }


def search(
    collection: Collection,
    *,
    samples: int = 8,
    base: TrainingConfig = TrainingConfig(epochs=10, threads=1),  # noqa: B008
    space: dict[str, Any] | None = None,
    seed: int = 0,
    cpus_per_trial: float = 1.0,
) -> SearchResult:
    """Run `samples` trials over `space` (default: `default_space()`), best A_w first."""
    base = replace(base, seed=seed)
    trainable = tune.with_resources(
        tune.with_parameters(_trial, collection=collection, base=base), {"cpu": cpus_per_trial}
    )
    tuner = tune.Tuner(
        trainable,
        param_space=space if space is not None else default_space(),
        tune_config=tune.TuneConfig(
            metric=METRIC,
            mode="max",
            num_samples=samples,
            search_alg=BasicVariantGenerator(random_state=seed),
        ),
    )
    grid = tuner.fit()
    best = grid.get_best_result(metric=METRIC, mode="max")
    trials = sorted(
        ({**r.config, **{k: r.metrics[k] for k in (METRIC, "wrong_confident")}}
         for r in grid if r.metrics and METRIC in r.metrics),
        key=lambda row: -row[METRIC],
    )  # fmt: skip
    return SearchResult(replace(base, **best.config), float(best.metrics[METRIC]), trials)
