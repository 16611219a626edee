"""The GRU classifier f⁻¹ and its loss (paper, section III-C, eq. 2, Table I); needs torch.

Only training imports this module: run-time inference is `runtime.UserModel`, in numpy.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import nn

from assistio.usermodel.dataset import FEATURES, OUTPUTS


class IntentGRU(nn.Module):
    """Stacked GRU over the window, a linear layer on its last output; softmax gives p."""

    def __init__(
        self, hidden: int = 60, layers: int = 3, dropout: float = 0.2, features: int = FEATURES
    ) -> None:
        super().__init__()
        between = dropout if layers > 1 else 0.0  # torch applies it between layers only
        self.gru = nn.GRU(features, hidden, layers, batch_first=True, dropout=between)
        self.head = nn.Linear(hidden, len(OUTPUTS))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Logits (B, 4) of windows (B, 10, 6); softmax is left to the loss and to inference."""
        out, _ = self.gru(x)
        return self.head(out[:, -1])


def normalised_entropy(p: torch.Tensor) -> torch.Tensor:
    """Entropy of each row of p divided by log(K), in [0, 1]: the paper's H."""
    return -(p * torch.log(p.clamp_min(1e-12))).sum(-1) / math.log(p.shape[-1])


@dataclass(frozen=True)
class LossTerms:
    total: torch.Tensor
    cross_entropy: torch.Tensor
    weighted_accuracy: torch.Tensor  # soft A_w
    penalty: torch.Tensor  # soft P


def interface_aware_loss(
    logits: torch.Tensor,
    target: torch.Tensor,
    *,
    alpha: float = 1.0,
    beta: float = 2.0,
    epsilon: float = 0.1,
    tau: float = 0.02,
) -> LossTerms:
    """L = CE − α·A_w + β·P with differentiable A_w and P.

    The paper's A_w and P count predictions that are confident (H < ε) and right or wrong;
    counts have no gradient. Here confidence is c = sigmoid((ε − H)/τ), a soft step at ε,
    and right/wrong are the probability of the true class p and 1 − p:
    A_w = mean(c·p), P = mean(c·(1 − p)). Then −α·A_w + β·P = mean(c·(β − (α + β)·p)):
    the gradient sharpens a prediction when p > β/(α + β) (2/3 for α 1, β 2) and blurs it
    above ε otherwise, i.e. it teaches the model to be unsure exactly where it would be
    wrong, which is what keeps wrong predictions from replacing the measured action.

    A target of -1 (`dataset.NO_OUTPUT`, an intended null the filter could replace) has
    no cross-entropy and p = 0: only the penalty, which pushes H above ε there.
    """
    log_p = torch.log_softmax(logits, dim=-1)
    p = log_p.exp()
    labelled = target >= 0  # NO_OUTPUT (-1): no output is right, only P applies
    ce = (nn.functional.nll_loss(log_p[labelled], target[labelled]) if bool(labelled.any())
          else logits.sum() * 0.0)  # fmt: skip
    confident = torch.sigmoid((epsilon - normalised_entropy(p)) / tau)
    p_true = p.gather(1, target.clamp_min(0)[:, None]).squeeze(1) * labelled
    a_w = (confident * p_true).mean()
    penalty = (confident * (1.0 - p_true)).mean()
    return LossTerms(ce - alpha * a_w + beta * penalty, ce, a_w, penalty)
