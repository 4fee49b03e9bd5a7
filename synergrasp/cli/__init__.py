"""The ``synergrasp`` command: one entry point, a subcommand per job.

Bad input never shows a traceback: library errors (:class:`synergrasp.errors.SynergraspError`)
and OS errors become one line on stderr and exit code 1; usage errors are one line too and exit 2.
The library's logged warnings (what was skipped or lost) print as one ``warning: ...`` line each.
"""

from __future__ import annotations

import importlib
import logging
import pkgutil
import sqlite3
import sys

from synergrasp.cli.app import app
from synergrasp.errors import SynergraspError

# Every other module of this package registers its commands on the app when imported.
for _module in pkgutil.iter_modules(__path__):
    if _module.name not in ("app", "common"):
        importlib.import_module(f"{__name__}.{_module.name}")


def _one_line_warning(message, category, filename, lineno, line=None) -> str:
    """Warnings print as one ``warning: ...`` line (not Python's two lines with the source)."""
    return f"warning: {str(message).splitlines()[0] if str(message) else category.__name__}\n"


class _OneLine(logging.Handler):
    """The library's logged warnings as one ``warning: ...`` line each on the current stderr."""

    def emit(self, record: logging.LogRecord) -> None:
        text = record.getMessage()
        sys.stderr.write(f"warning: {text.splitlines()[0] if text else record.levelname}\n")


def _log_warnings_in_one_line() -> None:
    logger = logging.getLogger("synergrasp")
    if not any(isinstance(h, _OneLine) for h in logger.handlers):
        logger.addHandler(_OneLine(logging.WARNING))


def main(argv: list[str] | None = None) -> int:
    """Run the CLI. With ``argv`` given (tests), return the exit code; otherwise exit with it."""
    import warnings

    from synergrasp.cli.common import err_console

    warnings.formatwarning = _one_line_warning
    _log_warnings_in_one_line()
    from typer import Abort
    from typer._click.exceptions import ClickException

    try:
        result = app(args=argv, prog_name="synergrasp", standalone_mode=False)
        code = result if isinstance(result, int) else 0  # --help and typer.Exit give their exit code
    except ClickException as exc:  # a usage error: one line, not click's usage box
        if exc.format_message():  # empty when the help was shown for a bare command
            sys.stderr.write(f"error: {exc.format_message()} (see --help)\n")
        code = exc.exit_code
    except Abort:
        sys.stderr.write("aborted\n")
        code = 1
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
    except KeyboardInterrupt:
        err_console.print("interrupted", style="red")
        code = 130
    except (SynergraspError, OSError, MemoryError) as exc:
        sys.stderr.write(f"error: {exc}\n")
        code = 1
    except sqlite3.Error as exc:  # the store names the cause of its own; this is the net under it
        sys.stderr.write(f"error: database: {exc}\n")
        code = 1
    if argv is None:
        sys.exit(code)
    return code
