"""The README's Python example runs as written (its lines are read from README.md, so they cannot drift)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

README = Path(__file__).resolve().parents[2] / "README.md"


def _example() -> str:
    section = README.read_text().split("## In Python", 1)[1]
    return re.search(r"```python\n(.*?)```", section, re.S).group(1)


@pytest.mark.slow
def test_readme_python_example_runs(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    exec(compile(_example(), str(README), "exec"), {"__name__": "readme_example"})
    out = capsys.readouterr().out
    assert re.search(r"Q \d+\.\d{3}, lifted: (True|False)", out)
    assert (tmp_path / "study" / "grasps.sqlite").is_file() and len(list((tmp_path / "study").glob("*.mcap"))) == 3
