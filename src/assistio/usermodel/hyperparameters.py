"""The training configuration of a user model, readable without torch.

Studies key their cached models on it and the command line fills it in, neither of which
should need torch installed.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

#: What training learns from a given configuration and collection; raised whenever the
#: training code changes that (2: the closed-loop round feeds Algorithm 1's previous
#: command, not the guarded output), so models cached by it (the ADL study) retrain.
TRAINING_REVISION = 2


@dataclass(frozen=True)
class TrainingConfig:
    """Architecture and hyperparameters; the defaults are the paper's Table I."""

    hidden: int = 60
    layers: int = 3
    dropout: float = 0.2
    lr: float = 1e-4
    weight_decay: float = 5e-4
    alpha: float = 1.0
    beta: float = 2.0
    epsilon: float = 0.1
    #: Width of the soft confidence step at ε (see model.interface_aware_loss).
    tau: float = 0.02
    lr_factor: float = 0.8
    #: Ours, as is `patience`: at lr 1e-4 the validation loss still falls by ~0.003 an
    #: epoch late in training but jumps by 0.01-0.03 from epoch to epoch, so a short
    #: patience (2 and 5 before) cut the rate and stopped noisy (severe) users at 10-12
    #: epochs while they were still improving. Now the rate is cut after 4 epochs without
    #: a better validation loss and training stops after 8: one cut, then 4 more epochs.
    lr_patience: int = 3
    #: At most, in the first pass; early stopping may end sooner. With the closed-loop
    #: round this keeps a 7-minute session under 5 minutes of training on one core.
    epochs: int = 36
    batch_size: int = 64
    #: Early stopping: epochs without a better validation loss.
    patience: int = 8
    #: Share of the collection held out for testing (the paper's 20 %), then the share of
    #: the rest used for validation; both split by time.
    holdout: float = 0.2
    validation: float = 0.15
    measured_previous: float = 0.5
    #: Closed-loop rounds after the first pass (DAgger): run Algorithm 1 with the model
    #: over the training windows, add them with the previous action it commanded, and train
    #: on, because at run time the model is fed its own output, mistakes included.
    rounds: int = 1
    #: At most, per closed-loop round (early stopping as in the first pass); a round's
    #: epoch costs two of the first pass (the aggregate holds both sets).
    round_epochs: int = 5
    #: Share of training windows with a random previous action: the fed-back action can
    #: be wrong, and a model that trusts it blindly locks onto its own mistakes.
    random_previous: float = 0.2
    #: Train the intended-null windows the filter may act on to be uncertain (NO_OUTPUT).
    null_windows: bool = True
    noise: float = 0.01
    seed: int = 0
    #: A GRU this small gains little from more threads, and on a busy machine extra
    #: threads spin against each other (10x slower on 2 loaded cores); one is also fixed.
    threads: int = 1

    @classmethod
    def as_in_paper(cls, **changes: Any) -> TrainingConfig:
        """The paper's training (III-D): the intended previous action on every window, no
        closed-loop round, no intended-null windows; the same architecture and Table I.

        Its model learns to copy the previous action it is handed. Scored the paper's way
        (`evaluation.open_loop` with the intended previous action) it reproduces Table II;
        fed its own commands, as the filter does, it keeps its first mistake
        (docs/results/ia-eval-paper.txt). Kept for that comparison, not for deployment.
        """
        paper = cls(measured_previous=0.0, random_previous=0.0, rounds=0, null_windows=False)
        return dataclasses.replace(paper, **changes)
