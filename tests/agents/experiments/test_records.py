"""The records stream: start, refuse, resume, mismatch; the streamed map and its stop."""

import json
import time

import pytest

from agents.experiments.parallel import parallel_map, run_streamed
from agents.experiments.records import (
    Interrupted,
    RecordStream,
    StreamError,
    StreamMismatchError,
)

SETTINGS = {"episodes": 4, "agents": ("hzd",), "seed": 0}


def _square(x):
    return {"x": x, "square": x * x, "pair": (x, -x)}


def _stop_at_two(x):
    if x == 2:
        raise KeyboardInterrupt
    return _square(x)


def _refuse_the_first_two(x):
    if x < 2:
        raise AssertionError(f"task {x} ran again")
    return _square(x)


def _sleep(seconds):
    time.sleep(seconds)
    return seconds


def test_a_stream_keeps_each_record_and_resumes_with_the_same_settings(tmp_path):
    path = tmp_path / "r.jsonl"
    with RecordStream.open(path, "test", SETTINGS) as stream:
        kept = stream.append(("hzd", "on", 0), _square(3))
        # On disk at once, as it reads back (the tuple becomes a list).
        assert len(path.read_text().splitlines()) == 2
        assert kept == {"x": 3, "square": 9, "pair": [3, -3]}
    header = json.loads(path.read_text().splitlines()[0])
    assert header == {"stream": "test", "version": 1,
                      "settings": {"episodes": 4, "agents": ["hzd"], "seed": 0}}
    with pytest.raises(StreamError, match="exists .* add --resume"):
        RecordStream.open(path, "test", SETTINGS)
    with RecordStream.open(path, "test", SETTINGS, resume=True) as stream:
        assert stream.done == {("hzd", "on", 0): kept}
        stream.append(("hzd", "on", 1), _square(4))
    with RecordStream.open(path, "test", SETTINGS, resume=True) as stream:
        assert list(stream.done) == [("hzd", "on", 0), ("hzd", "on", 1)]


def test_resume_refuses_other_settings_naming_them_and_other_streams(tmp_path):
    path = tmp_path / "r.jsonl"
    RecordStream.open(path, "test", SETTINGS).close()
    with pytest.raises(StreamMismatchError) as exc:
        RecordStream.open(path, "test", {**SETTINGS, "episodes": 5, "seed": 1}, resume=True)
    message = str(exc.value)
    assert "episodes 4 there, 5 now" in message and "seed 0 there, 1 now" in message
    assert "agents" not in message and len(message.splitlines()) == 1
    with pytest.raises(StreamError, match="not a other records stream"):
        RecordStream.open(path, "other", SETTINGS, resume=True)
    with pytest.raises(StreamError, match="no records at"):
        RecordStream.open(tmp_path / "none.jsonl", "test", SETTINGS, resume=True)
    (tmp_path / "bad.jsonl").write_text("not json\n")
    with pytest.raises(StreamError, match="not a records stream"):
        RecordStream.open(tmp_path / "bad.jsonl", "test", SETTINGS, resume=True)


def test_a_line_cut_short_by_a_kill_is_dropped_on_resume(tmp_path):
    path = tmp_path / "r.jsonl"
    with RecordStream.open(path, "test", SETTINGS) as stream:
        stream.append((0,), _square(0))
    with path.open("a") as fh:
        fh.write('{"key": [1], "rec')   # killed mid-write
    with RecordStream.open(path, "test", SETTINGS, resume=True) as stream:
        assert list(stream.done) == [(0,)]
        stream.append((1,), _square(1))
    lines = path.read_text().splitlines()
    assert len(lines) == 3 and json.loads(lines[2])["key"] == [1]


def test_run_streamed_skips_what_the_stream_holds_and_keeps_what_finished(tmp_path):
    path = tmp_path / "r.jsonl"
    tasks = {(x,): x for x in range(5)}
    with RecordStream.open(path, "test", SETTINGS) as stream, \
            pytest.raises(Interrupted) as exc:
        run_streamed(_stop_at_two, tasks, stream, unit="episode")
    assert (exc.value.finished, exc.value.total, exc.value.path) == (2, 5, path)
    assert str(exc.value).startswith("interrupted: 2 of 5 episodes finished, kept in")
    assert isinstance(exc.value, KeyboardInterrupt)   # Ctrl-C's meaning is kept
    with RecordStream.open(path, "test", SETTINGS, resume=True) as stream:
        assert list(stream.done) == [(0,), (1,)]
        done = run_streamed(_refuse_the_first_two, tasks, stream)
    fresh = run_streamed(_square, tasks, RecordStream.open(tmp_path / "f.jsonl", "t", {}))
    assert done == fresh and list(done) == list(tasks)
    with pytest.raises(Interrupted, match="none kept"):
        run_streamed(_stop_at_two, tasks)


def test_closing_the_parallel_map_early_stops_the_workers_at_once():
    results = parallel_map(_sleep, [0.0] + [30.0] * 3, workers=2)
    assert next(results) == 0.0
    start = time.perf_counter()
    results.close()   # what Ctrl-C in the consumer does
    assert time.perf_counter() - start < 5.0
