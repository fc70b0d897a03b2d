"""Seeds and hyperparameter sweeps: one :func:`~agents.training.sb3.train` per trial.

A trial is one configuration (a seed and one value per grid key) trained in its own
folder ``ROOT/<trial name>``, always with ``resume=True``: rerunning a sweep continues
every unfinished trial from its newest checkpoint and leaves finished ones as they are.
``backend="local"`` runs the trials one after the other in this process;
``backend="ray"`` runs them as a Ray Tune grid (``Tuner`` with a function trainable
calling the same ``train``), each trial reserving ``n_envs`` CPUs, on a local Ray
instance or the cluster at ``address`` (whose workers must see ``ROOT``: a shared
file system). ``ROOT/sweep.json`` lists every trial's last training and evaluation
rows and names the best trial (highest final evaluation success rate, then stones).
"""

from __future__ import annotations

import itertools
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import fields
from pathlib import Path
from typing import Any

from agents.training.config import TrainConfig
from agents.training.run import RunDir, read_rows

BACKENDS = ("local", "ray")
#: Short names of grid keys (``--grid lr=3e-4,1e-4``).
ALIASES = {"lr": "learning_rate"}


def parse_grid(items: Sequence[str]) -> dict[str, list[Any]]:
    """``["lr=3e-4,1e-4", "residual_scale=0.1,0.2"]`` as ``{field: [values]}``.

    Keys are :class:`TrainConfig` fields (dashes read as underscores, ``lr`` is
    ``learning_rate``); values are parsed as the field's default is typed.

    Raises:
        ValueError: for a malformed item, an unknown or repeated key, or a value that
            does not parse.
    """
    defaults = {f.name: f.default for f in fields(TrainConfig)}
    grid: dict[str, list[Any]] = {}
    for item in items:
        key, sep, values = item.partition("=")
        key = ALIASES.get(key.strip(), key.strip().replace("-", "_"))
        if not sep or not values:
            raise ValueError(f"a grid item is KEY=V1,V2,..., got {item!r}")
        if key not in defaults or key == "seed":
            raise ValueError(f"unknown grid key {key!r} (seeds go in --seeds): expected one "
                             f"of {sorted(set(defaults) - {'seed'})}")
        if key in grid:
            raise ValueError(f"grid key {key!r} is given twice")
        grid[key] = [_parse(key, defaults[key], v.strip()) for v in values.split(",")]
    return grid


def _parse(key: str, default: Any, text: str) -> Any:
    """One grid value, typed as the field's default."""
    try:
        if isinstance(default, bool):
            if text not in ("on", "off", "true", "false"):
                raise ValueError("expected on/off")
            return text in ("on", "true")
        if isinstance(default, int):
            return int(text)
        if isinstance(default, float):
            return float(text)
        return text
    except ValueError as err:
        raise ValueError(f"grid key {key}: cannot read {text!r} ({err})") from None


def trial_configs(base: TrainConfig, seeds: Sequence[int],
                  grid: Mapping[str, Sequence[Any]]) -> dict[str, TrainConfig]:
    """Every trial of the sweep, by name (``seed0`` or ``lr3e-04_seed0``-style names).

    Raises:
        ValueError: for an empty seed list, or a grid value the configuration refuses.
    """
    if not seeds:
        raise ValueError("a sweep needs at least one seed")
    out = {}
    keys = list(grid)
    for values in itertools.product(*(grid[k] for k in keys)):
        for seed in seeds:
            changes = dict(zip(keys, values, strict=True), seed=seed)
            name = "_".join(f"{k}{v:g}" if isinstance(v, float) else f"{k}{v}"
                            for k, v in changes.items())
            out[name] = TrainConfig.from_dict({**base.to_dict(), **changes})
    return out


def trial_summary(run_dir: str | Path) -> dict[str, Any]:
    """A trial's last progress and evaluation rows (None where it has none)."""
    run = RunDir(run_dir)

    def last(rows: list[dict[str, float]]) -> dict[str, float | None] | None:
        # NaN (nothing measured) as None: sweep.json stays standard JSON.
        return ({k: None if math.isnan(v) else v for k, v in rows[-1].items()}
                if rows else None)
    return {"dir": str(run.root), "progress": last(read_rows(run.progress_csv)),
            "eval": last(read_rows(run.eval_csv))}


def _score(summary: dict[str, Any]) -> tuple[float, float]:
    """The ranking key of a trial: final evaluation success rate, then stones."""
    last = summary["eval"] or {}
    return tuple(-1.0 if last.get(key) is None else last[key]
                 for key in ("success_rate", "mean_stones"))


def _train_trial(spec: dict[str, Any]) -> dict[str, Any]:
    """Train (or resume) one trial and summarize it; Ray Tune's trainable calls this."""
    from agents.training.sb3 import train

    train(spec["dir"], TrainConfig.from_dict(spec["config"]), resume=True)
    return trial_summary(spec["dir"])


def _tune_trainable(params: dict[str, Any]) -> None:
    """Ray Tune function trainable: one trial, its summary reported once."""
    from ray import tune

    summary = _train_trial(params["trial"])
    success, stones = _score(summary)
    tune.report({"eval_success_rate": success, "eval_mean_stones": stones})


def sweep(root: str | Path, base: TrainConfig, seeds: Sequence[int],
          grid: Mapping[str, Sequence[Any]] | None = None, backend: str = "local",
          address: str | None = None) -> dict[str, Any]:
    """Train every trial (see the module docstring) and write ``ROOT/sweep.json``.

    Args:
        root: the sweep's folder (one sub-folder per trial).
        base: the configuration every trial starts from.
        seeds: the seeds of every grid point.
        grid: field -> values (:func:`parse_grid`); None: seeds only.
        backend: "local" (one trial after the other) or "ray" (Ray Tune).
        address: the Ray cluster (``ray.init(address)``); None: a local instance (or
            the one already running in this process).

    Returns:
        ``{"trials": {name: summary}, "best": name}`` (also ``ROOT/sweep.json``).

    Raises:
        ValueError: for an unknown backend, or a trial configuration refused.
    """
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
    root = Path(root).resolve()
    configs = trial_configs(base, seeds, grid or {})
    specs = {name: {"dir": str(root / name), "config": cfg.to_dict()}
             for name, cfg in configs.items()}
    if backend == "local":
        summaries = {name: _train_trial(spec) for name, spec in specs.items()}
    else:
        _tune(root, list(specs.values()), base.n_envs, address)
        summaries = {name: trial_summary(spec["dir"]) for name, spec in specs.items()}
    result = {"trials": summaries, "best": max(summaries, key=lambda n: _score(summaries[n]))}
    (root / "sweep.json").write_text(json.dumps(result, indent=2) + "\n")
    return result


def _tune(root: Path, specs: list[dict[str, Any]], cpus: int, address: str | None) -> None:
    """Run the trials as a Ray Tune grid search (one CPU per environment)."""
    import ray
    from ray import tune

    started = not ray.is_initialized()
    if started:
        ray.init(address=address)
    try:
        tuner = tune.Tuner(
            tune.with_resources(_tune_trainable, {"cpu": cpus}),
            param_space={"trial": tune.grid_search(specs)},
            run_config=tune.RunConfig(name="tune", storage_path=str(root / "ray"), verbose=0))
        results = tuner.fit()
        errors = [str(r.error) for r in results if r.error is not None]
        if errors:
            raise RuntimeError(f"{len(errors)} trial(s) failed: {errors[0]}")
    finally:
        if started:
            ray.shutdown()
