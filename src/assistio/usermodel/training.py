"""Train a user model from a collection (paper Table I); needs torch (`assistio[train]`).

At run time the filter feeds the model its own previous command, so after a first pass
on the intended and measured previous actions, closed-loop rounds (DAgger) run
Algorithm 1 over the training windows and train on with the previous action it actually
commanded, mistakes included: a model that only ever saw a correct previous action
copies it and locks onto its own errors.

Seeded and deterministic: the seed drives the split-independent parts (previous-action
swaps, upsampling noise, weight init, batch order, dropout), torch runs deterministic
algorithms on a fixed number of threads, so one seed on one machine gives one model.
"""

from __future__ import annotations

import copy
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import torch

from assistio.usermodel import modelfile
from assistio.usermodel.dataset import (
    Collection,
    TrainingArrays,
    Windows,
    build_windows,
    split_by_time,
    training_arrays,
)
from assistio.usermodel.evaluation import Scores, closed_loop, score
from assistio.usermodel.hyperparameters import TrainingConfig
from assistio.usermodel.model import IntentGRU, interface_aware_loss
from assistio.usermodel.runtime import UserModel


@dataclass(frozen=True)
class Progress:
    epoch: int
    epochs: int
    train_loss: float
    validation_loss: float
    best: bool
    #: 0 for the first pass, then the closed-loop round.
    round: int = 0
    rounds: int = 0


@dataclass(frozen=True)
class TrainingResult:
    model: modelfile.ModelFile
    validation: Scores
    test: Scores | None
    epochs: int
    seconds: float


@contextmanager
def _deterministic(seed: int, threads: int) -> Iterator[None]:
    threads_before = torch.get_num_threads()
    deterministic_before = torch.are_deterministic_algorithms_enabled()
    torch.manual_seed(seed)
    torch.set_num_threads(threads)
    torch.use_deterministic_algorithms(True)
    try:
        yield
    finally:
        torch.use_deterministic_algorithms(deterministic_before)
        torch.set_num_threads(threads_before)


def split(collection: Collection, config: TrainingConfig) -> tuple[Windows, Windows, Windows]:
    """Training, validation and test windows, in time order, none sharing a sample."""
    windows = build_windows(collection)
    if config.holdout > 0:
        rest, test = split_by_time(windows, 1.0 - config.holdout)
    else:
        rest, test = windows, windows.select(np.zeros(len(windows), bool))
    fit, validation = split_by_time(rest, 1.0 - config.validation)
    return fit, validation, test


def train(
    collection: Collection,
    config: TrainingConfig | None = None,
    progress: Callable[[Progress], None] | None = None,
) -> TrainingResult:
    """Fit an IntentGRU on the collection (default: `TrainingConfig()`); scores are
    closed-loop (`evaluation.score`)."""
    config = config or TrainingConfig()
    started = time.perf_counter()
    fit, validation, test = split(collection, config)
    if len(fit.non_null()) == 0 or len(validation.non_null()) == 0:
        raise ValueError("the collection has too few prompted samples to train on")
    with _deterministic(config.seed, config.threads):
        net, epochs = _fit(fit, validation, config, progress)
    runtime = _runtime(net, config)
    tensors = {k: v.detach().numpy().copy() for k, v in net.state_dict().items()}
    meta = runtime.meta
    val_scores = score(runtime, validation)
    test_scores = score(runtime, test) if len(test.non_null()) else None
    seconds = time.perf_counter() - started
    meta["training"] = {
        "config": asdict(config),
        "epochs": epochs,
        "seconds": round(seconds, 2),
        "windows": {"train": len(fit), "validation": len(validation), "test": len(test)},
        "validation": asdict(val_scores),
        "test": asdict(test_scores) if test_scores else None,
        "collection": {k: collection.meta.get(k) for k in ("source", "severity", "seed")},
    }
    return TrainingResult(
        modelfile.ModelFile(tensors, meta), val_scores, test_scores, epochs, seconds
    )


def _fit(
    fit: Windows,
    validation: Windows,
    config: TrainingConfig,
    progress: Callable[[Progress], None] | None,
) -> tuple[IntentGRU, int]:
    """A first pass on intended/measured previous actions, then the closed-loop rounds.

    Each round adds the training windows with the previous action the current model
    commanded (the DAgger aggregate: earlier rounds stay, so the model does not forget
    the states its earlier self got into) and validates in closed loop too, so early
    stopping judges the model as the filter will use it.
    """
    pool = [first_pass_arrays(fit, config)]
    val_set = _tensors(training_arrays(
        validation, seed=config.seed + 1, measured_previous=config.measured_previous,
        balance=False, null_windows=config.null_windows,
    ))  # fmt: skip
    net = IntentGRU(config.hidden, config.layers, config.dropout)
    optimiser = torch.optim.Adam(net.parameters(), lr=config.lr, weight_decay=config.weight_decay)
    order = torch.Generator().manual_seed(config.seed)
    epochs = 0
    for round_ in range(config.rounds + 1):
        if round_:
            model = _runtime(net, config)
            pool.append(training_arrays(
                fit, seed=config.seed + 2 * round_, previous=closed_loop(model, fit)[1],
                noise=config.noise, random_previous=config.random_previous,
                null_windows=config.null_windows,
            ))  # fmt: skip
            val_set = _tensors(training_arrays(
                validation, previous=closed_loop(model, validation)[1], balance=False,
                null_windows=config.null_windows,
            ))  # fmt: skip
        train_set = _tensors(_concatenate(pool))
        epochs += _pass(net, optimiser, train_set, val_set, config, order, round_, progress)
    return net.eval(), epochs


def first_pass_arrays(fit: Windows, config: TrainingConfig) -> TrainingArrays:
    """The balanced training set of the first pass: intended, measured or random previous
    actions, hard actions upsampled."""
    return training_arrays(
        fit, seed=config.seed, measured_previous=config.measured_previous, noise=config.noise,
        random_previous=config.random_previous, null_windows=config.null_windows,
    )  # fmt: skip


def _pass(
    net: IntentGRU,
    optimiser: torch.optim.Optimizer,
    train_set: tuple[torch.Tensor, torch.Tensor],
    val_set: tuple[torch.Tensor, torch.Tensor],
    config: TrainingConfig,
    order: torch.Generator,
    round_: int,
    progress: Callable[[Progress], None] | None,
) -> int:
    """Epochs with early stopping; leaves `net` at its best validation epoch."""
    limit = config.round_epochs if round_ else config.epochs
    scheduler = torch.optim.lr_scheduler.ReduceLROnPlateau(
        optimiser, factor=config.lr_factor, patience=config.lr_patience
    )
    best, best_state, stale, epoch = float("inf"), copy.deepcopy(net.state_dict()), 0, 0
    for epoch in range(1, limit + 1):
        train_loss = _epoch(net, optimiser, train_set, config, order)
        val_loss = _validation_loss(net, val_set, config)
        scheduler.step(val_loss)
        improved = val_loss < best
        if improved:
            best, best_state, stale = val_loss, copy.deepcopy(net.state_dict()), 0
        else:
            stale += 1
        if progress is not None:
            progress(Progress(epoch, limit, train_loss, val_loss, improved, round_, config.rounds))
        if stale >= config.patience:
            break
    net.load_state_dict(best_state)
    return epoch


def _runtime(net: IntentGRU, config: TrainingConfig) -> UserModel:
    """The numpy runtime of the current weights: what the filter would run."""
    tensors = {k: v.detach().numpy().copy() for k, v in net.state_dict().items()}
    meta = modelfile.describe(
        hidden=config.hidden, layers=config.layers, dropout=config.dropout,
        epsilon=config.epsilon, training={},
    )  # fmt: skip
    return UserModel(modelfile.ModelFile(tensors, meta))


def _concatenate(arrays: list[TrainingArrays]) -> TrainingArrays:
    return TrainingArrays(np.concatenate([a.x for a in arrays]),
                          np.concatenate([a.y for a in arrays]))  # fmt: skip


def _tensors(arrays: TrainingArrays) -> tuple[torch.Tensor, torch.Tensor]:
    return torch.from_numpy(arrays.x), torch.from_numpy(arrays.y)


def _loss(net: IntentGRU, x: torch.Tensor, y: torch.Tensor, config: TrainingConfig) -> Any:
    return interface_aware_loss(
        net(x), y, alpha=config.alpha, beta=config.beta, epsilon=config.epsilon, tau=config.tau
    ).total


def _epoch(
    net: IntentGRU,
    optimiser: torch.optim.Optimizer,
    data: tuple[torch.Tensor, torch.Tensor],
    config: TrainingConfig,
    order: torch.Generator,
) -> float:
    net.train()
    x, y = data
    total = 0.0
    for batch in torch.randperm(len(y), generator=order).split(config.batch_size):
        optimiser.zero_grad()
        loss = _loss(net, x[batch], y[batch], config)
        loss.backward()
        optimiser.step()
        total += float(loss.detach()) * len(batch)
    return total / len(y)


def _validation_loss(
    net: IntentGRU, data: tuple[torch.Tensor, torch.Tensor], config: TrainingConfig
) -> float:
    net.eval()
    with torch.no_grad():
        return float(_loss(net, *data, config))
