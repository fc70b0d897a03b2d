"""The result tables of the README and docs/results.md are generated from their JSON."""

import importlib.util
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
BUILD = ROOT / "docs" / "results" / "build.py"


def _build():
    spec = importlib.util.spec_from_file_location("results_build", BUILD)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


def test_every_table_equals_what_its_json_gives():
    assert _build().main(["--check"]) == 0, "run make results"


def test_a_changed_figure_in_the_json_changes_the_table(tmp_path, monkeypatch):
    build = _build()
    sweep = next(r for r in build.RESULTS if r.name == "sweep")
    data = sweep.load()
    data[0]["violating_ticks"] += 7
    path = tmp_path / "sweep.json"
    path.write_text(json.dumps(data))
    changed = build.Result(**{**sweep.__dict__, "path": str(path)})
    assert changed.readme(changed.load()) != sweep.readme(sweep.load())


def test_every_result_names_the_command_that_writes_its_json():
    for result in _build().RESULTS:
        assert result.path in result.command or result.command == "make bench"
        assert (ROOT / result.path).is_file(), result.path
