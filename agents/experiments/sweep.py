"""``stepstone sweep``: the paper's experiment over payloads, controllers and physics.

Runs :func:`agents.experiments.reproduce.reproduce` on the paper's stones for every
combination and formats the reports as the README's markdown tables.
"""

from __future__ import annotations

from collections.abc import Sequence

from agents.experiments.parallel import parallel_map
from agents.experiments.reproduce import ReproduceSettings, reproduce, summary_cell
from agents.experiments.tables import format_table


def _sweep_one(job: tuple[ReproduceSettings, str]) -> dict:
    settings, physics = job
    return reproduce(settings, physics=physics)[1]


def sweep(
    payloads: Sequence[float], controllers: Sequence[str] = ("robust", "nominal"),
    physics: Sequence[str] = ("hybrid",), gait_library: bool = True, steps: int = 10,
    workers: int = 1,
) -> list[dict]:
    """``reproduce`` on the paper's stones for every (physics, controller, payload).

    Args:
        payloads: true payloads, kg.
        controllers: "robust" and/or "nominal".
        physics: "hybrid" and/or "mujoco".
        gait_library: switch gaits (else the shipped gait alone).
        steps: stones per run.
        workers: processes (runs are independent and deterministic).

    Returns:
        The reports, in the order physics, controller, payload.
    """
    jobs = [(ReproduceSettings(controller=c, payload_kg=float(p), steps=steps,
                               gait_library=gait_library), ph)
            for ph in physics for c in controllers for p in payloads]
    order = {(s.controller, s.payload_kg, ph): k for k, (s, ph) in enumerate(jobs)}
    reports = list(parallel_map(_sweep_one, jobs, workers))
    return sorted(reports, key=lambda r: order[(r["controller"], r["payload_kg"],
                                               r["physics"])])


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
