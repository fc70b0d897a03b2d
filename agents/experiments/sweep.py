"""``stepstone sweep``: the paper's experiment over payloads, controllers and physics.

Runs :func:`agents.experiments.reproduce.reproduce` on the paper's stones for every
combination and formats the reports as the README's markdown tables. Each finished
run's report can be streamed to disk and a stopped sweep resumed
(:func:`~agents.experiments.parallel.run_streamed`).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from agents.experiments.parallel import run_streamed
from agents.experiments.records import RecordStream
from agents.experiments.reproduce import ReproduceSettings, reproduce, summary_cell
from agents.experiments.tables import format_table

#: The ``stream`` of a sweep's records stream (:mod:`agents.experiments.records`).
STREAM_KIND = "stepstone sweep"


def _sweep_one(job: tuple[ReproduceSettings, str]) -> dict:
    settings, physics = job
    return reproduce(settings, physics=physics)[1]


def sweep(
    payloads: Sequence[float], controllers: Sequence[str] = ("robust", "nominal"),
    physics: Sequence[str] = ("hybrid",), gaits: str = "library", steps: int = 10,
    workers: int = 1, records: str | Path | None = None, resume: bool = False,
) -> list[dict]:
    """``reproduce`` on the paper's stones for every (physics, controller, payload).

    Args:
        payloads: true payloads, kg.
        controllers: "robust" and/or "nominal".
        physics: "hybrid" and/or "mujoco".
        gaits: the gaits walked (:data:`~agents.experiments.options.GAIT_SETS`).
        steps: stones per run.
        workers: processes (runs are independent and deterministic).
        records: stream each finished run's report to this JSON-lines file
            (:mod:`agents.experiments.records`); None: no stream.
        resume: continue the stream ``records`` (same settings): run only the
            (physics, controller, payload) runs it lacks.

    Returns:
        The reports, in the order physics, controller, payload.

    Raises:
        agents.experiments.records.Interrupted: on Ctrl-C; the finished runs are in
            the stream.
    """
    jobs = {(ph, c, float(p)): (ReproduceSettings(controller=c, payload_kg=float(p),
                                                  steps=steps, gaits=gaits), ph)
            for ph in physics for c in controllers for p in payloads}
    settings = {"payloads": [float(p) for p in payloads], "controllers": list(controllers),
                "physics": list(physics), "gaits": gaits, "steps": steps}
    stream = RecordStream.open(records, STREAM_KIND, settings,
                                                            resume)
    with stream:
        return list(run_streamed(_sweep_one, jobs, stream, workers, unit="run").values())


def sweep_table(reports: Sequence[dict]) -> str:
    """The reports of :func:`sweep` as a markdown table, and the largest payloads.

    One row per payload, one column per (controller, physics), then the gaits the
    robust controller chose where the library ran.
    """
    columns = list(dict.fromkeys((r["controller"], r["physics"]) for r in reports))
    payloads = list(dict.fromkeys(r["payload_kg"] for r in reports))
    by = {(r["controller"], r["physics"], r["payload_kg"]): r for r in reports}
    gait_cols = [c for c in columns
                 if c[0] == "robust" and any("gait_choices" in by.get((*c, p), {})
                                             for p in payloads)]
    table_columns = [("payload", "payload", "s")]
    table_columns += [(f"{c}, {ph}", f"{c}, {ph}", "s") for c, ph in columns]
    table_columns += [(f"gaits, {c} {ph}", f"gaits, {c} {ph}", "s") for c, ph in gait_cols]
    rows = []
    for p in payloads:
        row = {"payload": f"{p:g} kg"}
        row.update({f"{c}, {ph}": summary_cell(by[(c, ph, p)]) for c, ph in columns})
        row.update({f"gaits, {c} {ph}": " ".join(map(str, by[(c, ph, p)].get("gait_choices",
                                                                              [])))
                    for c, ph in gait_cols})
        rows.append(row)
    lines = [format_table(rows, table_columns, markdown=True), ""]
    for c, ph in columns:
        ok = [p for p in payloads
              if by[(c, ph, p)]["violating_ticks"] == 0 and by[(c, ph, p)]["failure"] is None]
        best = f"{max(ok):g} kg" if ok else "none"
        lines.append(f"largest payload with zero violations, {c} on {ph}: {best}")
    return "\n".join(lines)
