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


def test_the_layout_table_names_every_module():
    """A newcomer finds each idea's file from the README's layout table: every module is named in its folder's row."""
    section = README.read_text().split("## Layout", 1)[1].split("\n## ", 1)[0]
    rows = {}
    for line in section.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) == 3 and cells[0].startswith("`"):
            rows[cells[0].strip("`").rstrip("/")] = set(re.findall(r"`([^`]+)`", cells[2]))
    root = README.parent
    assert {"synergrasp", "capture", "estimation", "database", "synthesis", "robot", "datasets"} <= set(rows)
    missing = []
    for folder, named in rows.items():
        for path in sorted((root / folder).rglob("*.py")):
            sub = path.relative_to(root / folder)
            if path.name == "__init__.py" or (len(sub.parts) > 1 and (folder + "/" + sub.parts[0]) in rows):
                continue
            if path.name not in named and path.stem not in named:
                missing.append(str(path.relative_to(root)))
    assert not missing, f"not in the README's layout table: {missing}"
