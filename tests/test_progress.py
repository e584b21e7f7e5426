"""Terminal progress bars: one per phase, ended when the phase is done, bytes in binary units."""

from __future__ import annotations

import io

from moc.progress import TerminalProgress, terminal_progress


def _lines(out: io.StringIO) -> list[str]:
    """The bars as they were last drawn, one per line (tqdm redraws a line after a \\r)."""
    return [line.rsplit("\r", 1)[-1] for line in out.getvalue().split("\n") if line.strip()]


def test_each_phase_gets_a_bar_that_ends_when_the_phase_is_done() -> None:
    out = io.StringIO()
    progress = TerminalProgress(file=out)
    for done in range(4):
        progress("crops", done, 3)
    progress("crops", 3, 3)  # repeated: nothing more is drawn
    progress("set", 1, 3)
    progress("set", 4, 4)  # the phase found more work on the way
    progress("set", 0, 2)  # counting again from lower: a new bar
    progress.close()
    lines = _lines(out)
    assert [line.split(":")[0].strip() for line in lines] == ["crops", "set", "set"]
    assert "100%" in lines[0] and "3/3" in lines[0]
    assert "4/4" in lines[1]
    assert "0/2" in lines[2]


def test_transfers_count_bytes_in_binary_units() -> None:
    out = io.StringIO()
    progress = TerminalProgress(byte_units=True, file=out)
    progress("upload", 0, 0)  # nothing to send: a bar that is done at once
    progress("upload", 0, 3 << 20)
    progress("upload", 3 << 20, 3 << 20)
    lines = _lines(out)
    assert len(lines) == 2
    assert "3.00M/3.00M" in lines[1]


def test_no_callback_when_progress_is_off() -> None:
    assert terminal_progress(False) is None
    assert isinstance(terminal_progress(True, byte_units=True), TerminalProgress)
