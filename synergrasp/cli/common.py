"""What every command shares: consoles, JSON output, progress bars that stay quiet off a terminal."""

from __future__ import annotations

import contextlib
import json
import sys
from typing import Callable, Iterable, Iterator, TypeVar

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


@contextlib.contextmanager
def progress_bar(label: str, total: int, shown: bool = True) -> Iterator[Callable[[str], None]]:
    """A progress bar with throughput and ETA on a terminal (silent otherwise, or when not
    ``shown``); yields ``advance(description)``, called once per finished item."""
    if not (shown and sys.stdout.isatty()):
        yield lambda description="": None
        return
    from rich.progress import (BarColumn, MofNCompleteColumn, Progress, ProgressColumn, TextColumn, TimeElapsedColumn,
                               TimeRemainingColumn)
    from rich.text import Text

    class Throughput(ProgressColumn):
        def render(self, task) -> Text:
            return Text("" if not task.speed else f"{60.0 * task.speed:.1f}/min", style="cyan")

    columns = (TextColumn(label), BarColumn(), MofNCompleteColumn(), Throughput(), TimeElapsedColumn(),
               TextColumn("ETA"), TimeRemainingColumn(), TextColumn("{task.description}"))
    with Progress(*columns, console=console, transient=True) as bar:
        task = bar.add_task("", total=total)
        yield lambda description="": bar.update(task, advance=1, description=description)


def key_value_table(title: str, rows: dict) -> Table:
    """A two-column table for short human summaries."""
    table = Table(title=title, show_header=False)
    table.add_column(style="bold")
    table.add_column()
    for key, value in rows.items():
        table.add_row(str(key), str(value))
    return table
