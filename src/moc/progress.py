"""Progress bars on the terminal (tqdm) for the progress callbacks of scans and transfers."""

from __future__ import annotations

import sys
from collections.abc import Callable
from typing import Any, TextIO

from tqdm import tqdm

ProgressCallback = Callable[[str, int, int], None]


class TerminalProgress:
    """A progress callback (phase, done, total) drawing one bar per phase on stderr.

    A bar ends when its phase is done (done >= total); a new phase, or the same phase
    counting from lower again (a second upload), starts a new bar below it.
    """

    def __init__(self, *, byte_units: bool = False, file: TextIO | None = None) -> None:
        """Bars counting steps, or bytes (shown in KiB, MiB, ... with a rate); on file or stderr."""
        self.byte_units = byte_units
        self.file = file
        self._bar: tqdm[Any] | None = None
        self._phase = ""
        self._last: tuple[str, int, int] | None = None

    def __call__(self, phase: str, done: int, total: int) -> None:
        """Show that phase has done done of total."""
        if self._last == (phase, done, total):  # callers may repeat themselves: no redraw
            return
        self._last = (phase, done, total)
        bar = self._bar
        if bar is None or phase != self._phase or done < bar.n:
            self.close()
            bar = self._bar = self._open(phase, max(total, done, 0))
            self._phase = phase
        if bar.total != max(total, done, 0):  # some phases learn more work as they go
            bar.total = max(total, done, 0)
            bar.refresh()
        bar.update(done - bar.n)
        if done >= total:
            self.close()

    def close(self) -> None:
        """End the current bar (drawn at its last count) if one is open."""
        if self._bar is not None:
            self._bar.close()
            self._bar = None

    def _open(self, phase: str, total: int) -> tqdm[Any]:
        return tqdm(
            desc=f"  {phase}",
            total=total,
            unit="B" if self.byte_units else " steps",
            unit_scale=self.byte_units,
            unit_divisor=1024,
            file=self.file if self.file is not None else sys.stderr,
            dynamic_ncols=True,
            leave=True,
        )


def terminal_progress(enabled: bool, *, byte_units: bool = False) -> ProgressCallback | None:
    """A TerminalProgress callback, or None (no progress shown) when not enabled."""
    return TerminalProgress(byte_units=byte_units) if enabled else None
