"""What every command shares: consoles, JSON output, progress bars that stay quiet off a terminal."""

from __future__ import annotations

import json
import sys
from typing import Iterable, Iterator, TypeVar

from rich.console import Console
from rich.table import Table

from synergrasp.atomic import json_default

T = TypeVar("T")

console = Console()
err_console = Console(stderr=True)


def emit_json(obj: dict) -> None:
    """Print one JSON object on stdout (for ``--json``)."""
    sys.stdout.write(json.dumps(obj, default=json_default) + "\n")
    sys.stdout.flush()


def progress(items: Iterable[T], total: int | None = None, description: str = "") -> Iterator[T]:
    """Iterate with a rich progress bar on a terminal, silently otherwise."""
    if not sys.stdout.isatty():
        yield from items
        return
    from rich.progress import track

    yield from track(items, total=total, description=description, console=console, transient=True)


def key_value_table(title: str, rows: dict) -> Table:
    """A two-column table for short human summaries."""
    table = Table(title=title, show_header=False)
    table.add_column(style="bold")
    table.add_column()
    for key, value in rows.items():
        table.add_row(str(key), str(value))
    return table
