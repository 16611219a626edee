"""Training the default user model on a 7-minute session, against a bare torch loop.

Measured: ``training.train`` with the default ``TrainingConfig`` (what ``assistio train``
runs) on one simulated collection session of a moderate user, the paper's ~7 minutes
with breaks: the whole run, and its time per epoch (the interface-aware loss, the
validation loss each epoch, early stopping, the closed-loop round).

Anchor: a bare torch loop over the same training arrays with the same network, batch
size, optimiser and thread count, plain cross-entropy and nothing else, timed for a few
epochs before and after the measured run so machine noise hits both alike. The ratio of
the two per-epoch times is what the trainer adds to the network's own cost.

Target: the whole training <= 300 s on 2 cores. Printed, never asserted.

    python benchmarks/ia_map_training.py [--severity moderate] [--seed 0] [--anchor-epochs 2]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from assistio.collection import TaskSettings
from assistio.usermodel.hyperparameters import TrainingConfig
from assistio.usermodel.model import IntentGRU
from assistio.usermodel.training import Progress, first_pass_arrays, split, train
from assistio_sims.operators.collection_user import simulated_session

TARGET_S = 300.0


def bare_epochs(x: torch.Tensor, y: torch.Tensor, config: TrainingConfig, epochs: int) -> float:
    """Seconds per epoch of a plain cross-entropy loop over (x, y)."""
    torch.set_num_threads(config.threads)
    torch.manual_seed(config.seed)
    net = IntentGRU(config.hidden, config.layers, config.dropout).train()
    optimiser = torch.optim.Adam(net.parameters(), lr=config.lr, weight_decay=config.weight_decay)
    labelled = y >= 0  # the NO_OUTPUT windows have no cross-entropy; the time is the same
    order = torch.Generator().manual_seed(config.seed)
    started = time.perf_counter()
    for _ in range(epochs):
        for batch in torch.randperm(len(y), generator=order).split(config.batch_size):
            optimiser.zero_grad()
            logits = net(x[batch])
            keep = labelled[batch]
            loss = torch.nn.functional.cross_entropy(logits[keep], y[batch][keep])
            loss.backward()
            optimiser.step()
    return (time.perf_counter() - started) / epochs


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--severity", default="moderate")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--anchor-epochs", type=int, default=2,
                        help="bare epochs before and after the measured run")  # fmt: skip
    args = parser.parse_args()

    config = TrainingConfig(seed=args.seed)
    session = simulated_session(args.severity, args.seed, 0, TaskSettings())
    task_s = float(np.count_nonzero(session.phase != 0)) / 120.0
    fit, _, _ = split(session, config)
    arrays = first_pass_arrays(fit, config)
    x, y = torch.from_numpy(arrays.x), torch.from_numpy(arrays.y)
    print(f"{args.severity} user, seed {args.seed}: collection {task_s:.0f} s with breaks, "
          f"{len(y)} training windows (balanced), batch {config.batch_size}, "
          f"{config.threads} thread(s)")  # fmt: skip

    before = bare_epochs(x, y, config, args.anchor_epochs)
    stamps: list[float] = []

    def progress(p: Progress) -> None:
        stamps.append(time.perf_counter())

    started = time.perf_counter()
    result = train(session, config, progress)
    total = time.perf_counter() - started
    after = bare_epochs(x, y, config, args.anchor_epochs)

    bare = (before + after) / 2
    per_epoch = float(np.median(np.diff([started, *stamps])))
    print(f"bare torch loop      {bare:7.2f} s/epoch (before {before:.2f}, after {after:.2f})")
    print(f"assistio train       {per_epoch:7.2f} s/epoch (median), {result.epochs} epochs, "
          f"{total:.0f} s in all")  # fmt: skip
    print(f"ratio                {per_epoch / bare:7.2f}x the bare loop per epoch")
    verdict = "met" if total <= TARGET_S else "NOT met"
    print(f"target: whole training <= {TARGET_S:.0f} s: {verdict} ({total:.0f} s)")


if __name__ == "__main__":
    main()
