"""Output options checked before any work runs, the records stream's path, Ctrl-C's line.

A command that runs for long (``evaluate``, ``sweep``, ``scenarios``) calls
:func:`check_outputs` first: every file and folder it will write is checked (not
created) before the first episode, so that a bad path fails at once, in one line
naming the option (exit code 2), instead of after the work is done. The same
commands stream their records as they finish (``--records``, by default next to
``--json``, removed when the run completes; :mod:`agents.experiments.records`) and
answer Ctrl-C with
:func:`interrupted`: one line on stderr, exit code 130.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

#: The exit code of a run stopped by Ctrl-C (128 + SIGINT), as a shell reports it.
EXIT_INTERRUPTED = 130
RECORDS_HELP = ("stream each finished {unit}'s record to this JSON-lines file as it "
                "finishes, and keep it (default: the --json path with .jsonl, removed once "
                "the outputs are written; none without --json)")
RESUME_HELP = ("continue a stopped run (the same command): read the records stream, run "
               "only the {unit}s it lacks and write the report of the whole run; refused "
               "when the stream's settings differ, naming them")


class OutputPathError(ValueError):
    """An output option that cannot be written (one line, naming the option)."""


def _existing_ancestor(path: Path) -> Path:
    """The nearest of ``path`` and its parents that exists."""
    while not path.exists() and path != path.parent:
        path = path.parent
    return path


def _check_creatable(option: str, path: Path) -> None:
    """``path`` (absent) can be made: its nearest existing parent is a writable folder."""
    ancestor = _existing_ancestor(path.parent)
    if not ancestor.is_dir():
        raise OutputPathError(f"{option}: cannot create {path}: {ancestor} is a file, "
                              "not a folder")
    if not os.access(ancestor, os.W_OK | os.X_OK):
        raise OutputPathError(f"{option}: cannot create {path}: {ancestor} is not writable")


def check_output_file(option: str, path: str | Path) -> Path:
    """A file an option will write: not a folder, writable or creatable; returns it."""
    p = Path(path)
    if p.is_dir():
        raise OutputPathError(f"{option}: {p} is a folder, not a file")
    if p.exists():
        if not os.access(p, os.W_OK):
            raise OutputPathError(f"{option}: {p} is not writable")
    else:
        _check_creatable(option, p)
    return p


def check_output_dir(option: str, path: str | Path) -> Path:
    """A folder an option will write into: a writable folder, or creatable; returns it."""
    p = Path(path)
    if p.exists():
        if not p.is_dir():
            raise OutputPathError(f"{option}: {p} is a file, not a folder")
        if not os.access(p, os.W_OK | os.X_OK):
            raise OutputPathError(f"{option}: {p} is not writable")
    else:
        _check_creatable(option, p)
    return p


def records_path(args: argparse.Namespace) -> Path | None:
    """The records stream of a command: ``--records``, else ``--json`` with ``.jsonl``."""
    if getattr(args, "records", None):
        return Path(args.records)
    if not getattr(args, "json", None):
        return None
    path = Path(args.json).with_suffix(".jsonl")
    if path == Path(args.json):
        raise OutputPathError(f"--json: {path} is where the records stream would go: "
                              "name the stream with --records")
    return path


def check_outputs(args: argparse.Namespace, files: tuple[str, ...] = ("json",),
                  folders: tuple[str, ...] = (), stream: bool = False) -> Path | None:
    """Check the output options of ``args`` before any work; return the records path.

    Args:
        args: the parsed options.
        files: the options (attribute names) naming files to write.
        folders: the options naming folders to write into.
        stream: the command streams records (``--records``, ``--resume``).

    Raises:
        OutputPathError: a path that cannot be written, or two options naming one
            file; the message names the option.
    """
    named: dict[Path, str] = {}
    checks = [(name, check_output_file) for name in files]
    checks += [(name, check_output_dir) for name in folders]
    for name, check in checks:
        value = getattr(args, name, None)
        if value is not None:
            option = "--" + name.replace("_", "-")
            path = check(option, value).resolve()
            if path in named:
                raise OutputPathError(f"{option} and {named[path]} name the same path {value}")
            named[path] = option
    records = records_path(args) if stream else None
    if records is not None:
        check_output_file("--records", records)
        if records.resolve() in named:
            raise OutputPathError(f"--records and {named[records.resolve()]} name the same "
                                  f"path {records}")
    if stream and args.resume and records is None:
        raise OutputPathError("--resume: give --records or --json (the stream to resume)")
    return records


def drop_default_stream(args: argparse.Namespace, records: Path | None) -> None:
    """Remove the records stream once the outputs are written, unless --records named it.

    The default stream is a working file: the --json output holds every record.
    """
    if records is not None and not getattr(args, "records", None):
        records.unlink(missing_ok=True)


def add_stream_arguments(parser: argparse.ArgumentParser, unit: str) -> None:
    """``--records`` and ``--resume`` of a command that streams its ``unit`` records."""
    parser.add_argument("--records", default=None, metavar="PATH.jsonl",
                        help=RECORDS_HELP.format(unit=unit))
    parser.add_argument("--resume", action="store_true", help=RESUME_HELP.format(unit=unit))


def interrupted(command: str, error: KeyboardInterrupt) -> int:
    """Say in one line on stderr what a Ctrl-C kept; return :data:`EXIT_INTERRUPTED`."""
    message = str(error) or "interrupted"  # a bare KeyboardInterrupt says nothing
    print(f"stepstone {command}: {message}", file=sys.stderr)
    return EXIT_INTERRUPTED
