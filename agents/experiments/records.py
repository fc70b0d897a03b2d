"""Records streamed to disk as a long run's tasks finish, so that no finished work is lost.

A stream is a JSON-lines file: the first line is a header
``{"stream": KIND, "version": 1, "settings": {...}}`` holding every setting the
records depend on, then one line ``{"key": [...], "record": {...}}`` per finished
task, appended (and flushed) the moment the task finishes. ``evaluate``, ``sweep``
and ``scenarios`` write one; a run stopped for any reason (Ctrl-C, a crash, a lost
machine) leaves its finished records there, and :meth:`RecordStream.open` with
``resume=True`` reads them back, so that only the missing tasks run again. A resumed
stream must have been written with the same settings (:class:`StreamMismatchError`
names the ones that differ); a last line cut short by a kill mid-write is dropped.
"""

from __future__ import annotations

import json
from collections.abc import Hashable, Mapping
from pathlib import Path
from typing import IO, Any

VERSION = 1


class StreamError(ValueError):
    """A records stream that cannot be written or resumed (one-line message)."""


class StreamMismatchError(StreamError):
    """A stream resumed with other settings than those it was written with."""


class Interrupted(KeyboardInterrupt):
    """A run stopped by Ctrl-C (SIGINT), its finished records kept in the stream.

    Attributes:
        finished: tasks finished (in the stream, resumed ones included).
        total: tasks of the run.
        path: the stream holding them (None: no stream, nothing kept).
        unit: what a task is, for the message ("episode").
    """

    def __init__(self, finished: int, total: int, path: Path | None,
                 unit: str = "task") -> None:
        self.finished, self.total, self.path, self.unit = finished, total, path, unit
        super().__init__(finished, total, path, unit)

    def __str__(self) -> str:
        done = f"interrupted: {self.finished} of {self.total} {self.unit}s finished"
        if self.path is None:
            return f"{done}, none kept (no records stream was given)"
        return f"{done}, kept in {self.path}; run the same command with --resume to finish"


def _jsonable(value: Any) -> Any:
    """``value`` as JSON reads it back (tuples become lists), to compare settings."""
    return json.loads(json.dumps(value))


class RecordStream:
    """An open records stream: the records found in it, and :meth:`append` for new ones.

    Attributes:
        path: the JSON-lines file (None: a stream kept in memory only).
        done: key -> record of the finished tasks: those read back (resumed), then
            those appended, in file order.
    """

    def __init__(self, path: Path | None = None, handle: IO[str] | None = None,
                 done: dict[Hashable, Any] | None = None) -> None:
        self.path, self._handle, self.done = path, handle, {} if done is None else done

    @classmethod
    def open(cls, path: str | Path | None, kind: str, settings: Mapping[str, Any],
             resume: bool = False) -> RecordStream:
        """Start a stream, or resume one written with the same ``kind`` and ``settings``.

        Args:
            path: the JSON-lines file; None: a stream in memory (nothing kept).
            kind: what wrote it (e.g. ``"stepstone evaluate"``); a stream of another
                kind is not resumed.
            settings: every setting the records depend on (JSON-serializable).
            resume: read the records of an existing stream and append to it; False
                refuses an existing file, so that no earlier run's records are lost.

        Raises:
            StreamError: an existing file without ``resume``, no file or an unreadable
                one with ``resume``.
            StreamMismatchError: a resumed stream of other settings.
        """
        if path is None:
            if resume:
                raise StreamError("--resume: no records stream to resume")
            return cls()
        p = Path(path)
        header = {"stream": kind, "version": VERSION, "settings": _jsonable(dict(settings))}
        if not resume:
            if p.exists():
                raise StreamError(f"{p} exists (records of an earlier run): add --resume to "
                                  "continue that run, or remove the file")
            p.parent.mkdir(parents=True, exist_ok=True)
            handle = p.open("w")
            handle.write(json.dumps(header) + "\n")
            handle.flush()
            return cls(p, handle, {})
        if not p.is_file():
            raise StreamError(f"--resume: no records at {p} (run without --resume first)")
        done, complete = _read(p, header)
        with p.open("rb+") as fh:  # drop a last line cut short by a kill mid-write
            fh.truncate(complete)
        return cls(p, p.open("a"), done)

    def append(self, key: tuple[Any, ...], record: Any) -> Any:
        """Keep one finished task's record (on disk when this returns).

        Returns:
            The record as it reads back (tuples become lists), so that a run's
            records are the same whether they were resumed or not.
        """
        line = json.dumps({"key": list(key), "record": record})
        if self._handle is not None:
            self._handle.write(line + "\n")
            self._handle.flush()
        self.done[tuple(key)] = json.loads(line)["record"]
        return self.done[tuple(key)]

    def close(self) -> None:
        """Close the file (the records written stay)."""
        if self._handle is not None:
            self._handle.close()

    def __enter__(self) -> RecordStream:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _read(path: Path, header: dict[str, Any]) -> tuple[dict[Hashable, Any], int]:
    """The records of a stream written with ``header``, and the bytes of its whole lines."""
    data = path.read_bytes()
    complete = data.rfind(b"\n") + 1
    lines = data[:complete].decode().splitlines()
    try:
        found = json.loads(lines[0]) if lines else None
        entries = [json.loads(line) for line in lines[1:]]
        done = {tuple(e["key"]): e["record"] for e in entries}
    except (json.JSONDecodeError, KeyError, TypeError) as exc:
        raise StreamError(f"--resume: {path} is not a records stream ({exc})") from None
    if not isinstance(found, dict) or (found.get("stream"), found.get("version")) != (
            header["stream"], header["version"]):
        raise StreamError(f"--resume: {path} is not a {header['stream']} records stream "
                          f"(version {header['version']})")
    old, new = found.get("settings", {}), header["settings"]
    differ = [k for k in dict.fromkeys([*old, *new]) if old.get(k) != new.get(k)]
    if differ:
        raise StreamMismatchError(
            f"--resume: {path} was run with other settings: " + "; ".join(
                f"{k} {old.get(k)!r} there, {new.get(k)!r} now" for k in differ))
    return done, complete
