"""Print this folder's table: python benchmarks/results/2026-12-15-et-options/summarise.py

Per run: the mean over its log rows after the seed phase of the held-out model-quality
columns (each row scores the 20 episodes collected since the previous one), the mean of the
last 5 rows (the second half of the run), the final evaluation return and policy entropy.
"""

from pathlib import Path

import pandas as pd

HERE = Path(__file__).parent
RUNS = [
    "base",
    "mlp-weights",
    "mlp-trajectory",
    "ensemble-3",
    "paper-units",
    "half-life-100",
    "ema-cov-0.9",
]
COLUMNS = ["model_return_r2", "model_return_spearman", "model_return_mae", "model_gap"]


def main() -> None:
    print(
        "| run | R² (all rows) | Spearman (all rows) | MAE (all rows) | gap (all rows) "
        "| R² (last 5 rows) | Spearman (last 5 rows) | final eval return | final entropy |"
    )
    print("|---|" + "---:|" * 8)
    for run in RUNS:
        path = HERE / run / "progress.csv"
        if not (HERE / run / "summary.json").exists():
            continue
        rows = pd.read_csv(path).iloc[1:]  # row 0: before the seed phase, no model yet
        every, late = rows[COLUMNS].mean(), rows[COLUMNS].iloc[-5:].mean()
        last = rows.iloc[-1]
        print(
            f"| {run} | {every.model_return_r2:.3f} | {every.model_return_spearman:.3f} "
            f"| {every.model_return_mae:.2f} | {every.model_gap:.2f} "
            f"| {late.model_return_r2:.3f} | {late.model_return_spearman:.3f} "
            f"| {last.eval_return:.2f} | {last.entropy:.2f} |"
        )


if __name__ == "__main__":
    main()
