"""Progress bars for the long steps of the commands (reading a log, solving), on stderr.

They are shown on a terminal only (``rich``), so that logs and tests see plain output; the
commands print their results on stdout whatever the terminal.
"""

from __future__ import annotations

import sys


class _NoBar:
    def update(self, completed: float, info: str = "") -> None:
        pass


class _Bar:
    def __init__(self, progress, task):
        self._progress, self._task = progress, task

    def update(self, completed: float, info: str = "") -> None:
        self._progress.update(self._task, completed=completed, info=info)


class Progress:
    """``with Progress(enabled) as p: bar = p.bar('reading', total); bar.update(x, info)``."""

    def __init__(self, enabled: bool = True):
        self.enabled = enabled and sys.stderr.isatty()
        self._progress = None

    def __enter__(self) -> Progress:
        try:
            import rich  # noqa: F401  (a dependency; without it, no bars rather than no run)
        except ImportError:
            self.enabled = False
        if self.enabled:
            from rich.console import Console
            from rich.progress import (
                BarColumn,
                TaskProgressColumn,
                TextColumn,
                TimeElapsedColumn,
                TimeRemainingColumn,
            )
            from rich.progress import Progress as RichProgress

            self._progress = RichProgress(
                TextColumn("{task.description:<10}"),
                BarColumn(),
                TaskProgressColumn(),
                TimeElapsedColumn(),
                TimeRemainingColumn(),
                TextColumn("{task.fields[info]}"),
                console=Console(stderr=True),
            )
            self._progress.__enter__()
        return self

    def __exit__(self, *exc) -> None:
        if self._progress is not None:
            self._progress.__exit__(*exc)
            self._progress = None

    def bar(self, description: str, total: float | None):
        if self._progress is None:
            return _NoBar()
        return _Bar(self._progress, self._progress.add_task(description, total=total, info=""))
