"""The one table formatter of the command line and the reports: fixed width or markdown."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

#: A column: (key in the rows, header, format spec such as ".3f", "d" or "s").
Column = tuple[str, str, str]


def format_table(rows: Sequence[Mapping[str, Any]], columns: Sequence[Column],
                 markdown: bool = False) -> str:
    """Rows as a table, one column per (key, header, format); None prints as "-".

    Args:
        rows: the rows, each a mapping from column keys to values.
        columns: (key, header, format spec) per column.
        markdown: a markdown table (for the README) instead of fixed-width text.
    """
    cells = [[h for _, h, _ in columns]]
    for row in rows:
        cells.append(["-" if row.get(key) is None else format(row[key], fmt)
                      for key, _, fmt in columns])
    if markdown:
        lines = ["| " + " | ".join(cells[0]) + " |", "|" + "---|" * len(columns)]
        lines += ["| " + " | ".join(line) + " |" for line in cells[1:]]
        return "\n".join(lines)
    widths = [max(len(line[i]) for line in cells) for i in range(len(columns))]
    text = ["  ".join(f"{c:>{w}}" for c, w in zip(line, widths, strict=True)) for line in cells]
    text.insert(1, "-" * len(text[0]))
    return "\n".join(text)
