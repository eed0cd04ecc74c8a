"""Rich progress bars on stderr; ``quiet`` turns them off."""

from __future__ import annotations

import sys
from collections.abc import Callable, Iterator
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


@contextmanager
def phase_progress(quiet: bool = False) -> Iterator[Callable[[str, int, int], None] | None]:
    """A ``progress(phase, done, total)`` callback that draws one bar per phase on stderr, each
    added when its phase reports first; None when ``quiet``. An error leaves no bar behind, so
    its one line prints alone."""
    if quiet:
        yield None
        return
    with progress_bar() as bar:
        tasks: dict[str, int] = {}

        def progress(phase: str, done: int, total: int) -> None:
            if phase not in tasks:
                tasks[phase] = bar.add_task(phase, total=total)
            bar.update(tasks[phase], completed=done, total=total)

        try:
            yield progress
        except BaseException:
            bar.live.transient = True  # erased on a terminal, not printed to a file
            raise


def echo(message: str, quiet: bool = False, markup: bool = True) -> None:
    """A line of status on stderr (suppressed by ``quiet``). markup: read Rich markup
    (``[bold]``); False for a line with paths or units in brackets, printed as given."""
    if not quiet:
        Console(file=sys.stderr, soft_wrap=True).print(message, highlight=False, markup=markup)


def warn(message: str) -> None:
    """A warning on stderr, always shown."""
    Console(file=sys.stderr, soft_wrap=True).print(f"[yellow]warning:[/yellow] {message}", highlight=False)
