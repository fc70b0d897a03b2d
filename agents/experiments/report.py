"""An evaluation's result: its records and report, as tables, JSON, CSV and figures.

:class:`Evaluation` holds the settings and per-episode records of
:func:`agents.experiments.evaluation.evaluate` with the report computed from them
(:mod:`agents.experiments.summary`, :mod:`agents.experiments.paired`); it prints the
tables, writes and reads JSON, writes CSV and draws the figures. Evaluations run
separately on the same seeds are joined by :meth:`Evaluation.merge`.
"""

from __future__ import annotations

import csv
import json
from collections import Counter
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from agents.experiments.options import DEFAULT_REFERENCE
from agents.experiments.paired import PAIR_CONTEXT, PAIRED_METRICS, summarize_paired
from agents.experiments.summary import (
    ALL_BANDS,
    CONFIG_KEYS,
    METRICS,
    OPTIONAL_KEYS,
    config_keys,
    config_of,
    summarize,
    summarize_groups,
)
from agents.experiments.tables import format_table

REPORTS = ("compact", "full")
#: The compact table's metrics (the full table and the JSON/CSV have all).
COMPACT_METRICS = ("steps_completed", "violation_ticks", "intervention_rate",
                   "relaxed_ticks", "cost_of_transport")
#: The false-alarm column (:mod:`agents.experiments.summary`), where a row has one.
FALSE_ALARM = ("false_alarm", "false alarm (eps)", "s")
#: (key, header, format) of the landing and barrier columns (no interval).
LANDING_COLUMNS = (
    ("landing_error_mean_m", "land err mean m", ".4f"),
    ("landing_error_max_m", "land err max m", ".4f"),
    ("min_landing_margin_m", "min land margin m", ".4f"),
    ("min_barrier", "min barrier", ".4f"),
)



def short_name(spec: str) -> str:
    """A label for an agent spec: a learned policy's file name and its folder's name.

    The folder tells apart the runs of one study (``runs/train/s0/ppo_residual.zip``,
    ``runs/train/s1/ppo_residual.zip`` -> ``ppo:s0/ppo_residual.zip``, ...).
    """
    algo, sep, path = spec.partition(":")
    if not sep:
        return spec
    p = Path(path)
    return f"{algo}:{p.parent.name}/{p.name}" if p.parent.name else f"{algo}:{p.name}"



def _interval(lo_hi: Sequence[float], fmt: str = ".2f") -> str:
    return f"[{lo_hi[0]:{fmt}}, {lo_hi[1]:{fmt}}]"


def _metric_cells(row: dict[str, Any], metrics: Sequence[tuple[str, str, str]]
                  ) -> dict[str, str | None]:
    """A table row's metric cells (mean +- interval) and its landing cells."""
    cells = {key: _mean_cell(row, key, fmt) for key, _, fmt in metrics}
    for key, _, fmt in LANDING_COLUMNS:
        cells[key] = None if row[key] is None else format(row[key], fmt)
    return cells


def _diff_cell(row: dict[str, Any], key: str, fmt: str) -> str | None:
    """A comparison's paired difference with its interval (None without a pair)."""
    diff, ci = row.get(f"{key}_diff"), row.get(f"{key}_diff_ci95")
    if diff is None:
        return None
    return f"{diff:{fmt}} " + _interval(ci, fmt.lstrip("+"))


def _mean_cell(row: dict[str, Any], key: str, fmt: str) -> str | None:
    mean, half = row[key], row[f"{key}_ci95"]
    if mean is None:
        return None
    return format(mean, fmt) + ("" if half is None else f"±{half:{fmt}}")


@dataclass(frozen=True)
class Evaluation:
    """An evaluation's settings, per-episode records and report.

    Attributes:
        settings: the arguments, the episode seeds, the CoT formula and the wall time.
        records: one dict per episode (:mod:`agents.experiments.evaluation`), in configuration
            then episode order.
        table: one row per configuration and payload band
            (:func:`~agents.experiments.summary.summarize`).
        groups: one row per seed group and configuration
            (:func:`~agents.experiments.summary.summarize_groups`).
        paired: one row per configuration against the reference
            (:func:`~agents.experiments.paired.summarize_paired`; ``settings["reference"]``).
    """

    settings: dict[str, Any]
    records: tuple[dict[str, Any], ...]
    table: tuple[dict[str, Any], ...]
    groups: tuple[dict[str, Any], ...] = field(default=())
    paired: tuple[dict[str, Any], ...] = field(default=())

    @classmethod
    def from_records(cls, settings: dict[str, Any], records: Sequence[dict[str, Any]]
                     ) -> Evaluation:
        """The report of these records under ``settings``.

        ``settings`` gives the bootstrap's ``seed``, and the ``groups`` and the
        comparisons' ``reference`` when it has them.
        """
        records = tuple(records)
        seed = settings.get("seed", 0)
        reference = settings.get("reference")
        return cls(settings=settings, records=records, table=tuple(summarize(records)),
                   groups=tuple(summarize_groups(records, settings.get("groups") or {},
                                                 seed=seed)),
                   paired=tuple(summarize_paired(records, reference, seed=seed)
                                if reference else ()))

    @classmethod
    def merge(cls, evaluations: Sequence[Evaluation],
              reference: Sequence[str] | None = DEFAULT_REFERENCE) -> Evaluation:
        """One report over the records of several evaluations (e.g. run separately).

        Args:
            evaluations: evaluations whose records are joined (their seed groups too).
            reference: (agent spec, filter label) of the comparisons, or None.

        Raises:
            ValueError: for no evaluation, or an episode (configuration and seed) in
                two of them.
        """
        if not evaluations:
            raise ValueError("give at least one evaluation to merge")
        records = [r for ev in evaluations for r in ev.records]
        keys = (*CONFIG_KEYS[:2], *PAIR_CONTEXT, "seed")
        twice = [k for k, n in Counter(config_of(r, keys) for r in records).items() if n > 1]
        if twice:
            raise ValueError(f"{len(twice)} episodes are in two evaluations, e.g. {twice[0]}")
        groups: dict[str, list[str]] = {}
        for ev in evaluations:
            for label, members in (ev.settings.get("groups") or {}).items():
                groups.setdefault(label, list(members))
        settings = {"merged": [ev.settings for ev in evaluations],
                    "seed": evaluations[0].settings.get("seed", 0), "groups": groups,
                    "reference": list(reference) if reference else None}
        return cls.from_records(settings, records)

    def _config_columns(self) -> list[tuple[str, str, str]]:
        keys = config_keys(self.records)
        return [(k, k, "s") for k in keys]

    def _config_cells(self, row: dict[str, Any]) -> dict[str, Any]:
        cells = {k: str(row[k]) for k in config_keys(self.records)}
        cells["agent"] = short_name(row["agent"])
        return cells

    def format_table(self, markdown: bool = False, report: str = "compact") -> str:
        """The report as fixed-width text (or markdown).

        Args:
            markdown: a markdown table.
            report: "compact": one row per configuration, success with its Wilson
                interval and per payload band (successes / episodes), the main means
                with their t half widths; "full": one row per configuration and band,
                every figure.
        """
        if report not in REPORTS:
            raise ValueError(f"report must be one of {REPORTS}, got {report!r}")
        config = self._config_columns()
        if report == "full":
            return self._full_table(config, markdown)
        keys = [c for c, _, _ in config]
        by_band = {(config_of(r, keys), r["payload_band"]): r for r in self.table}
        bands = list(dict.fromkeys(band for _, band in by_band if band != ALL_BANDS))
        metrics = [m for m in METRICS if m[0] in COMPACT_METRICS]
        rows = []
        for row in (r for r in self.table if r["payload_band"] == ALL_BANDS):
            cells = {**self._config_cells(row), "episodes": row["episodes"],
                     "success": f"{row['success_rate']:.2f} "
                                + _interval(row["success_ci95"])}
            for band in bands:
                b = by_band.get((config_of(row, keys), band))
                cells[band] = None if b is None else f"{b['successes']}/{b['episodes']}"
            if row["false_alarm_rate"] is not None:
                cells["false_alarm"] = (f"{row['false_alarm_rate']:.3f} "
                                        f"({row['false_alarm_episodes']})")
            rows.append({**cells, **_metric_cells(row, metrics)})
        alarms = [FALSE_ALARM] if any("false_alarm" in r for r in rows) else []
        columns = [*config, ("episodes", "n", "d"), ("success", "success [95% Wilson]", "s"),
                   *((b, f"{b} kg", "s") for b in bands),
                   *((k, h, "s") for k, h, _ in metrics), *alarms,
                   *((k, h, "s") for k, h, _ in LANDING_COLUMNS[:1] + LANDING_COLUMNS[2:])]
        return format_table(rows, columns, markdown)

    def _full_table(self, config: list[tuple[str, str, str]], markdown: bool) -> str:
        rows = []
        for row in self.table:
            cells = {**self._config_cells(row), "payload_band": row["payload_band"],
                     "episodes": row["episodes"],
                     "success": f"{row['successes']} ({row['success_rate']:.2f}) "
                                + _interval(row["success_ci95"]),
                     "terminations": " ".join(f"{k}:{v}" for k, v in
                                              sorted(row["terminations"].items()))}
            rows.append({**cells, **_metric_cells(row, METRICS)})
        columns = [*config, ("payload_band", "payload kg", "s"), ("episodes", "n", "d"),
                   ("success", "success [95% Wilson]", "s"),
                   ("terminations", "terminations", "s"),
                   *((k, h, "s") for k, h, _ in METRICS),
                   *((k, h, "s") for k, h, _ in LANDING_COLUMNS)]
        return format_table(rows, columns, markdown)

    def format_groups(self, markdown: bool = False) -> str:
        """The seed groups' table: per-seed success, mean, IQM and its interval."""
        keys = [k for k in config_keys(self.records) if k != "agent"]
        rows = [{**{k: str(g[k]) for k in keys}, "group": g["group"], "seeds": g["seeds"],
                 "per_seed": " ".join(f"{v:.2f}" for v in g["per_seed_success"]),
                 "mean": g["mean_success"],
                 "iqm": f"{g['iqm_success']:.2f} " + _interval(g["iqm_ci95"])}
                for g in self.groups]
        columns = [("group", "group", "s"), *((k, k, "s") for k in keys),
                   ("seeds", "seeds", "d"), ("per_seed", "success per seed", "s"),
                   ("mean", "mean", ".2f"), ("iqm", "IQM [95% strat. bootstrap]", "s")]
        return format_table(rows, columns, markdown)

    def format_paired(self, markdown: bool = False) -> str:
        """The comparisons' table: pairs, the four counts, the difference, p, verdict."""
        context = [k for k in PAIR_CONTEXT if any(r.get(k) is not None for r in self.paired)]
        rows = [{"agent": short_name(r["agent"]), "filter": r["filter"],
                 **{k: str(r[k]) for k in context}, "reference": r["reference"],
                 "pairs": r["pairs"],
                 "counts": f"{r['both']} / {r['only_agent']} / {r['only_reference']} / "
                           f"{r['neither']}",
                 "diff": _diff_cell(r, "success", "+.2f"),
                 "p": r["p_value"], "verdict": r["verdict"],
                 **{k: _diff_cell(r, k, fmt) for k, _, fmt, _ in PAIRED_METRICS}}
                for r in self.paired]
        columns = [("agent", "agent", "s"), ("filter", "filter", "s"),
                   *((k, k, "s") for k in context), ("reference", "reference", "s"),
                   ("pairs", "pairs", "d"),
                   ("counts", "both / only agent / only ref / neither", "s"),
                   ("diff", "success diff [95% bootstrap]", "s"),
                   ("p", "McNemar exact p", ".3f"), ("verdict", "verdict", "s"),
                   *((k, h, "s") for k, h, _, _ in PAIRED_METRICS)]
        return format_table(rows, columns, markdown)

    def write_json(self, path: str | Path) -> Path:
        """Write settings, table, groups and records as JSON; return the path."""
        p = Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(json.dumps(asdict(self), indent=2) + "\n")
        return p

    @classmethod
    def read_json(cls, path: str | Path) -> Evaluation:
        """An evaluation written by :meth:`write_json`, its report recomputed.

        The table, groups and comparisons are recomputed from the records with this
        version's :mod:`~agents.experiments.summary` and
        :mod:`~agents.experiments.paired` (the records are what was measured).
        """
        data = json.loads(Path(path).read_text())
        return cls.from_records(data["settings"], data["records"])

    def write_csv(self, path: str | Path) -> Path:
        """Write the table as CSV (one row per configuration and band); return the path.

        Intervals become ``KEY_low`` / ``KEY_high`` columns, the termination counts a
        JSON object.
        """
        flat = []
        for row in self.table:
            out: dict[str, Any] = {}
            for key, value in row.items():
                if isinstance(value, dict):
                    out[key] = json.dumps(value, sort_keys=True)
                elif isinstance(value, list):
                    out[f"{key}_low"], out[f"{key}_high"] = value
                else:
                    out[key] = value
            flat.append(out)
        p = Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        with p.open("w", newline="") as fh:
            writer = csv.DictWriter(fh, fieldnames=list(dict.fromkeys(
                k for row in flat for k in row)))
            writer.writeheader()
            writer.writerows(flat)
        return p

    def plot_labels(self) -> tuple[list[str], str]:
        """Short labels of the configurations (report order) and what they share.

        A label names only the configuration fields that differ between the
        configurations (e.g. "hzd-library, on"); the fields they all share go into
        the second value, for the figures' titles (e.g. "hybrid, random").
        """
        cells = [self._config_cells(r) for r in self.table if r["payload_band"] == ALL_BANDS]
        keys = list(cells[0]) if cells else []
        named = [{k: f"{k} {c[k]}" if k in OPTIONAL_KEYS else c[k] for k in keys}
                 for c in cells]
        varying = [k for k in keys if len({c[k] for c in cells}) > 1] or keys[:1]
        shared = ", ".join(named[0][k] for k in keys if k not in varying) if cells else ""
        return [", ".join(c[k] for k in varying) for c in named], shared

    def plot(self, out_dir: str | Path) -> list[Path]:
        """Bar charts with 95 % intervals, success by payload band, landing error vs payload.

        Horizontal bars, one per configuration (:meth:`plot_labels`), the first on
        top as in the table; legends outside the data.

        Returns:
            The paths: ``bar_success_rate.png``, ``bar_KEY.png`` per metric of
            :data:`~agents.experiments.summary.METRICS`, ``success_by_payload_band.png``,
            ``landing_error_vs_payload.png``.
        """
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        overall = [r for r in self.table if r["payload_band"] == ALL_BANDS]
        labels, shared = self.plot_labels()
        suffix = f"\n{shared}" if shared else ""
        rates = np.array([r["success_rate"] for r in overall])
        cis = np.array([r["success_ci95"] for r in overall]).reshape(-1, 2)
        paths = [_bars(out / "bar_success_rate.png", labels, rates,
                       np.abs(cis.T - rates), "success rate",
                       "success rate (95 % Wilson interval)" + suffix)]
        for key, header, _ in METRICS:
            paths.append(_bars(out / f"bar_{key}.png", labels,
                               [np.nan if r[key] is None else r[key] for r in overall],
                               [r[f"{key}_ci95"] or 0.0 for r in overall], header,
                               f"{header} (mean, 95 % t interval)" + suffix))
        keys = config_keys(self.records)
        bands = list(dict.fromkeys(r["payload_band"] for r in self.table
                                   if r["payload_band"] != ALL_BANDS))
        by_band = {band: [next((b["success_rate"] for b in self.table
                                if b["payload_band"] == band
                                and config_of(b, keys) == config_of(r, keys)), np.nan)
                          for r in overall] for band in bands}
        paths.append(_band_bars(out / "success_by_payload_band.png", labels, by_band,
                                "success rate by payload band" + suffix))
        episodes = [[r for r in self.records if config_of(r, keys) == config_of(row, keys)]
                    for row in overall]
        half = max((0.5 * (r["start_window_m"][1] - r["start_window_m"][0])
                    for r in self.records if r["start_window_m"]), default=None)
        paths.append(_landing_scatter(out / "landing_error_vs_payload.png", labels, episodes,
                                      half, "landing error vs payload" + suffix))
        return paths


def _bar_figure(n: int, title: str) -> tuple[Any, Any]:
    """A figure sized for ``n`` horizontal bars (or groups of them), and its axes."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(7.0, 1.3 + 0.42 * max(n, 1) + 0.2 * title.count("\n")))
    return fig, fig.subplots()


def _bars(path: Path, labels: Sequence[str], values: Sequence[float], errs: Any,
          xlabel: str, title: str) -> Path:
    """One horizontal bar per configuration with its interval; returns the path."""
    fig, ax = _bar_figure(len(labels), title)
    y = np.arange(len(labels))
    ax.barh(y, values, xerr=errs, capsize=3, color="tab:blue", height=0.6)
    ax.set_yticks(y, labels, fontsize=8)
    ax.invert_yaxis()  # the first configuration on top, as in the table
    ax.set(xlabel=xlabel)
    ax.set_title(title, fontsize=9)
    ax.grid(axis="x", alpha=0.3)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    return path


def _band_bars(path: Path, labels: Sequence[str], by_band: dict[str, list[float]],
               title: str) -> Path:
    """Success per configuration, one bar per payload band; the legend on the right."""
    fig, ax = _bar_figure(len(labels) * max(1, len(by_band)) // 2 + 1, title)
    y = np.arange(len(labels))
    height = 0.8 / max(1, len(by_band))
    for j, (band, rates) in enumerate(by_band.items()):
        ax.barh(y + (j - 0.5 * (len(by_band) - 1)) * height, rates, height,
                label=f"{band} kg")
    ax.set_yticks(y, labels, fontsize=8)
    ax.invert_yaxis()
    ax.set(xlabel="success rate", xlim=(0.0, 1.0))
    ax.set_title(title, fontsize=9)
    ax.grid(axis="x", alpha=0.3)
    ax.legend(title="payload", fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    fig.savefig(path, dpi=110, bbox_inches="tight")
    return path


def _landing_scatter(path: Path, labels: Sequence[str],
                     episodes: Sequence[Sequence[dict[str, Any]]], half: float | None,
                     title: str) -> Path:
    """Every landing's error against the payload, per configuration; the legend right."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(7.0, 4.2))
    ax = fig.subplots()
    for eps, label in zip(episodes, labels, strict=True):
        ax.scatter([r["payload_kg"] for r in eps for _ in r["landing_errors_m"]],
                   [e for r in eps for e in r["landing_errors_m"]], s=10, alpha=0.6,
                   label=label)
    if half is not None:  # inside the window: below the stones' half width
        ax.axhspan(0.0, half, color="tab:green", alpha=0.12, zorder=0,
                   label=f"inside the window\n(half width {100 * half:.1f} cm)")
    ax.set(xlabel="payload (kg)", ylabel="|landing - window centre| (m)")
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    fig.savefig(path, dpi=110, bbox_inches="tight")
    return path
