"""``python -m benchmarks [--json FILE] [--quick]``: run the benchmarks, print, write JSON."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from benchmarks.bench import run_benchmarks


def main(argv: list[str] | None = None) -> int:
    """Run every benchmark; print the table and write the results as JSON."""
    parser = argparse.ArgumentParser(prog="python -m benchmarks", description=__doc__)
    parser.add_argument("--json", default="benchmarks/results.json",
                        help="where to write the results")
    parser.add_argument("--quick", action="store_true", help="fewer repetitions")
    args = parser.parse_args(argv)
    results = run_benchmarks(quick=args.quick)
    path = Path(args.json)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(results, indent=2) + "\n")
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
