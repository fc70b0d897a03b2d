"""Argument types, the table formatter and JSON output shared by the subcommands."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from stepstone_gym.validation import check_payload_range


def write_json(path: str | None, data: dict | list) -> None:
    """Write ``data`` as indented JSON to ``path`` (if given) and say so."""
    if path:
        p = Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(json.dumps(data, indent=2) + "\n")
        print(f"wrote {p}")


def floats(text: str) -> list[float]:
    """Comma-separated numbers, e.g. "0,5,10"."""
    try:
        return [float(x) for x in text.split(",")]
    except ValueError:
        raise SystemExit(f"expected comma-separated numbers, got {text!r}") from None


def table(rows: list[dict], columns: list[tuple[str, str, str]]) -> str:
    """Format rows as a fixed-width table; columns are (key, header, format)."""
    head = "  ".join(f"{h:>{max(len(h), 8)}}" for _, h, _ in columns)
    lines = [head, "-" * len(head)]
    for r in rows:
        cells = []
        for key, h, fmt in columns:
            v = r.get(key)
            text = "-" if v is None else format(v, fmt)
            cells.append(f"{text:>{max(len(h), 8)}}")
        lines.append("  ".join(cells))
    return "\n".join(lines)


def on_off(text: str) -> bool:
    """``on`` -> True, ``off`` -> False (an argparse type)."""
    if text not in ("on", "off"):
        raise argparse.ArgumentTypeError(f"expected 'on' or 'off', got {text!r}")
    return text == "on"


def on_off_list(text: str) -> tuple[str, ...]:
    """``on``, ``off`` or ``on,off`` as a tuple of modes (an argparse type)."""
    modes = tuple(m.strip() for m in text.split(",") if m.strip())
    for mode in modes:
        on_off(mode)
    if not modes:
        raise argparse.ArgumentTypeError("expected on, off or on,off")
    return modes


def payload_range(text: str) -> tuple[float, float]:
    """``LO:HI`` (or one value) in kg as a checked (low, high) pair (an argparse type)."""
    lo, sep, hi = text.partition(":")
    try:
        return check_payload_range((float(lo), float(hi) if sep else float(lo)))
    except ValueError as err:
        raise argparse.ArgumentTypeError(f"expected LO:HI in kg with 0 <= LO <= HI, got "
                                         f"{text!r} ({err})") from None
