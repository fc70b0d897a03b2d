"""Learning curves of training runs: success and intervention rates against steps and ticks.

:func:`learning_curves` reads the ``progress.csv`` and ``eval.csv`` tables of one or more
run folders (one per seed, :mod:`agents.training.run`), puts every run on a common
grid of policy steps (linear interpolation, within each run's own range) and writes
the mean, min and max over runs as a CSV (:data:`CURVE_COLUMNS`) and a PNG: success
rate and filter interventions per tick, in training (per rollout) and in the held-out
evaluations, against policy steps and ticks, the seed spread as a min-max band.
"""

from __future__ import annotations

import csv
import warnings
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from agents.training.run import RunDir, read_rows

#: The curves: (table, column) of every run folder.
CURVES = (("progress", "success_rate"), ("progress", "intervention_rate"),
          ("eval", "success_rate"), ("eval", "intervention_rate"))
#: Columns of the curves CSV: the grid (policy steps; mean ticks over runs), the
#: number of runs covering the grid point, then mean/min/max of each curve.
CURVE_COLUMNS = ("steps", "ticks", "runs", *(f"{table}_{column}_{stat}"
                                            for table, column in CURVES
                                            for stat in ("mean", "min", "max")))


def _on_grid(steps: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """``y(x)`` interpolated at ``steps`` (NaN outside x's range and at NaN samples)."""
    keep = np.isfinite(y)
    if keep.sum() == 0:
        return np.full(steps.shape, np.nan)
    out = np.interp(steps, x[keep], y[keep])
    out[(steps < x[keep][0]) | (steps > x[keep][-1])] = np.nan
    return out


def curve_table(run_dirs: Sequence[str | Path]) -> dict[str, np.ndarray]:
    """The curves of :data:`CURVE_COLUMNS` over the runs, each an (n,) array.

    The grid is the union of every run's progress steps.

    Raises:
        ValueError: when no run folder has a progress table.
    """
    runs = [RunDir(d) for d in run_dirs]
    tables = [{"progress": read_rows(r.progress_csv), "eval": read_rows(r.eval_csv)}
              for r in runs]
    missing = [str(r.root) for r, t in zip(runs, tables, strict=True) if not t["progress"]]
    if missing:
        raise ValueError(f"no progress.csv rows in {', '.join(missing)}")
    steps = np.unique(np.concatenate([[row["steps"] for row in t["progress"]]
                                      for t in tables]))

    def column(rows: list[dict[str, float]], key: str) -> np.ndarray:
        return np.array([row[key] for row in rows], dtype=float)

    ticks = np.stack([_on_grid(steps, column(t["progress"], "steps"),
                               column(t["progress"], "ticks")) for t in tables])
    out = {"steps": steps, "runs": np.isfinite(ticks).sum(axis=0).astype(float)}
    out["ticks"] = _nan_stat(np.nanmean, ticks)
    for table, key in CURVES:
        ys = np.stack([_on_grid(steps, column(t[table], "steps"), column(t[table], key))
                       if t[table] else np.full(steps.shape, np.nan) for t in tables])
        for stat, fn in (("mean", np.nanmean), ("min", np.nanmin), ("max", np.nanmax)):
            out[f"{table}_{key}_{stat}"] = _nan_stat(fn, ys)
    return out


def _nan_stat(fn: Callable[..., np.ndarray], ys: np.ndarray) -> np.ndarray:
    """``fn`` over runs (axis 0), NaN where no run has a value (without the warning)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return fn(ys, axis=0)


def learning_curves(run_dirs: Sequence[str | Path], png: str | Path,
                    csv_path: str | Path | None = None) -> dict[str, np.ndarray]:
    """Write the learning curves of ``run_dirs`` (one per seed) as PNG and CSV.

    Args:
        run_dirs: run folders (``stepstone train --out DIR``).
        png: the figure: a 2 x 2 grid, success rate (top) and interventions per tick
            (bottom) against policy steps (left) and ticks (right); training per
            rollout and held-out evaluation, mean over runs with a min-max band.
        csv_path: the table of :data:`CURVE_COLUMNS` (default: the PNG's path with
            ``.csv``).

    Returns:
        The table (see :func:`curve_table`).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    table = curve_table(run_dirs)
    png = Path(png)
    csv_path = Path(csv_path) if csv_path is not None else png.with_suffix(".csv")
    png.parent.mkdir(parents=True, exist_ok=True)
    csv_path.parent.mkdir(parents=True, exist_ok=True)
    with csv_path.open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(CURVE_COLUMNS)
        for i in range(len(table["steps"])):
            writer.writerow([f"{table[c][i]:.12g}" for c in CURVE_COLUMNS])
    fig, axes = plt.subplots(2, 2, figsize=(10, 6.5), sharex="col", sharey="row")
    for row, key in enumerate(("success_rate", "intervention_rate")):
        for col, x_key in enumerate(("steps", "ticks")):
            ax = axes[row, col]
            x = table[x_key]
            for table_name, label in (("progress", "training"), ("eval", "evaluation")):
                name = f"{table_name}_{key}"
                keep = np.isfinite(table[f"{name}_mean"])
                line, = ax.plot(x[keep], table[f"{name}_mean"][keep], label=label)
                ax.fill_between(x[keep], table[f"{name}_min"][keep],
                                table[f"{name}_max"][keep], color=line.get_color(), alpha=0.2)
            ax.grid(alpha=0.3)
            if row == 1:
                ax.set_xlabel("policy steps" if x_key == "steps" else "ticks (1 ms)")
            if col == 0:
                ax.set_ylabel("success rate" if row == 0 else "interventions per tick")
    axes[0, 0].legend(title=f"{len(run_dirs)} run(s): mean, min-max")
    fig.tight_layout()
    fig.savefig(png, dpi=120)
    plt.close(fig)
    return table
