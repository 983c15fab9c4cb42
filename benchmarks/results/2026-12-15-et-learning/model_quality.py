"""The world model's held-out on-policy accuracy in this folder's `et` runs (issue 15, item 1).

    python benchmarks/results/2026-12-15-et-learning/model_quality.py

Per task and seed, from each run's `progress.csv`: the means over the rows after the seed
phase (every row scores the episodes collected since the previous row, with the model as it
was before training on them) of `model_return_r2`, `model_return_spearman` and
`model_return_mae` (return units), the same over the last 5 rows, and `model_gap` (mean of
R_hat - R on the evaluation episodes; > 0: the policy looks better in the model than in the
env) at the last row and its maximum. Prints a Markdown table.
"""

from pathlib import Path

import pandas as pd

HERE = Path(__file__).parent


def main() -> None:
    print(
        "| task | seed | rows | R² (all rows) | Spearman (all rows) | MAE (all rows) "
        "| R² (last 5) | Spearman (last 5) | gap (last row) | gap (max) |"
    )
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for path in sorted(HERE.glob("*/et/seed*/progress.csv")):
        rows = pd.read_csv(path).dropna(subset=["model_return_r2"])
        if rows.empty:  # a run still in its seed phase
            continue
        last = rows.tail(5)
        print(
            f"| {path.parts[-4]} | {path.parts[-2][4:]} | {len(rows)} "
            f"| {rows.model_return_r2.mean():.2f} | {rows.model_return_spearman.mean():.2f} "
            f"| {rows.model_return_mae.mean():.1f} | {last.model_return_r2.mean():.2f} "
            f"| {last.model_return_spearman.mean():.2f} | {rows.model_gap.iloc[-1]:.1f} "
            f"| {rows.model_gap.max():.1f} |"
        )


if __name__ == "__main__":
    main()
