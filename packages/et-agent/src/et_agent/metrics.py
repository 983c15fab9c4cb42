"""How well the world model predicts returns it has not been trained on (pure functions).

Every function takes the model's predicted returns ``R_hat`` and the real returns ``R`` of the
same ``N`` episodes, as 1-D arrays or tensors in return units, and returns a float:

- :func:`r2`: coefficient of determination ``1 - sum (R_hat - R)^2 / sum (R - mean R)^2`` of
  the predictions themselves (not of a fitted line: a biased or mis-scaled model scores below
  its squared correlation, and a model worse than predicting the mean scores below 0);
- :func:`spearman`: Spearman's rank correlation (Pearson correlation of the ranks, ties given
  their average rank): whether the model orders episodes right, which is what a policy
  gradient through it needs;
- :func:`mae`: mean absolute error ``mean |R_hat - R|``, in return units;
- :func:`gap`: mean signed error ``mean(R_hat - R)``; on the policy's own (evaluation)
  episodes a large positive gap means the policy exploits the model.

Undefined values are NaN, never an exception: :func:`r2` and :func:`spearman` need ``N >= 2``
and real returns (for Spearman also predictions) that are not all equal; :func:`mae` and
:func:`gap` need ``N >= 1``.
"""

from __future__ import annotations

import math

import numpy as np

#: The ``progress.csv`` columns of :func:`return_prediction_quality` and of the gap.
QUALITY_COLUMNS = ("model_return_r2", "model_return_spearman", "model_return_mae", "model_gap")


def _pair(predicted, actual) -> tuple[np.ndarray, np.ndarray]:
    predicted = np.asarray(predicted, dtype=np.float64).reshape(-1)
    actual = np.asarray(actual, dtype=np.float64).reshape(-1)
    if predicted.shape != actual.shape:
        raise ValueError(
            f"predicted and actual returns must have the same length, got {predicted.shape[0]} "
            f"and {actual.shape[0]}"
        )
    return predicted, actual


def r2(predicted, actual) -> float:
    """``1 - SS_res / SS_tot``; NaN for ``N < 2`` or constant ``actual``."""
    predicted, actual = _pair(predicted, actual)
    total = np.square(actual - actual.mean()).sum() if len(actual) else 0.0
    if len(actual) < 2 or total == 0.0:
        return math.nan
    return float(1.0 - np.square(predicted - actual).sum() / total)


def _ranks(x: np.ndarray) -> np.ndarray:
    """Ranks 0..N-1 of ``x``, tied values sharing their average rank."""
    order = np.argsort(x, kind="stable")
    ranks = np.empty(len(x))
    ranks[order] = np.arange(len(x), dtype=np.float64)
    values, inverse = np.unique(x, return_inverse=True)
    sums = np.zeros(len(values))
    np.add.at(sums, inverse, ranks)
    return (sums / np.bincount(inverse))[inverse]


def spearman(predicted, actual) -> float:
    """Rank correlation in ``[-1, 1]``; NaN for ``N < 2`` or either input constant."""
    predicted, actual = _pair(predicted, actual)
    if len(actual) < 2:
        return math.nan
    a, b = _ranks(predicted), _ranks(actual)
    a, b = a - a.mean(), b - b.mean()
    scale = math.sqrt(float((a * a).sum() * (b * b).sum()))
    return math.nan if scale == 0.0 else float((a * b).sum() / scale)


def mae(predicted, actual) -> float:
    """``mean |R_hat - R|``; NaN for ``N = 0``."""
    predicted, actual = _pair(predicted, actual)
    return float(np.abs(predicted - actual).mean()) if len(actual) else math.nan


def gap(predicted, actual) -> float:
    """``mean(R_hat - R)``; NaN for ``N = 0``."""
    predicted, actual = _pair(predicted, actual)
    return float((predicted - actual).mean()) if len(actual) else math.nan


def return_prediction_quality(predicted, actual) -> dict[str, float]:
    """``model_return_r2``, ``model_return_spearman`` and ``model_return_mae`` of one set."""
    return {
        "model_return_r2": r2(predicted, actual),
        "model_return_spearman": spearman(predicted, actual),
        "model_return_mae": mae(predicted, actual),
    }
