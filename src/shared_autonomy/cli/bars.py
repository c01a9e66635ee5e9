"""The progress bars of the long commands (``study``, ``calibrate``, ``power``): one look."""

from __future__ import annotations

from typing import Any


def progress_bars() -> Any:
    """A ``rich`` progress display with the columns every command's bars share: the label,
    the bar, done of total and the time elapsed (use it as a context manager)."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeElapsedColumn

    return Progress(
        "[progress.description]{task.description}",
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
    )
