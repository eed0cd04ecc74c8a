"""Rich progress bars on stderr; ``quiet`` turns them off."""

from __future__ import annotations

import sys
from collections.abc import Iterator
from contextlib import contextmanager

from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn


@contextmanager
def progress_bar(quiet: bool = False) -> Iterator[Progress]:
    console = Console(file=sys.stderr)
    bar = Progress(TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
                   TimeElapsedColumn(), console=console, disable=quiet, transient=False)
    with bar:
        yield bar


def echo(message: str, quiet: bool = False, markup: bool = True) -> None:
    """A line of status on stderr (suppressed by ``quiet``). markup: read Rich markup
    (``[bold]``); False for a line with paths or units in brackets, printed as given."""
    if not quiet:
        Console(file=sys.stderr, soft_wrap=True).print(message, highlight=False, markup=markup)


def warn(message: str) -> None:
    """A warning on stderr, always shown."""
    Console(file=sys.stderr, soft_wrap=True).print(f"[yellow]warning:[/yellow] {message}", highlight=False)
