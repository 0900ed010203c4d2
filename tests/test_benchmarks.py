"""The benchmark scripts' argument checks: a misspelt object or run label stops before any run
(and before any compile), with a message that names it."""

from pathlib import Path

import pytest

from benchmarks import table1


def test_table1_rejects_an_unknown_object_before_running(tmp_path: Path):
    with pytest.raises(SystemExit, match="unknown object 'Salt shakr'.*Salt shaker"):
        table1.main(trials=1, objects=("Sponge", "Salt shakr"), json=tmp_path / "t.json")
    assert not (tmp_path / "t.json").exists()


def test_table1_rejects_an_unknown_compare_label_before_running(tmp_path: Path):
    with pytest.raises(SystemExit, match="unknown --compare run 'blnd'.*'blind'"):
        table1.main(trials=1, objects=("Sponge",), compare=("blnd",), json=tmp_path / "t.json")
    assert not (tmp_path / "t.json").exists()
