"""A one-line progress bar on a terminal stream, without a dependency.

It redraws only when the drawn line would change (at most ``width`` + 100 times a
run), so a long run does not spend its time writing to the terminal.
"""

from __future__ import annotations

from typing import TextIO


class Progress:
    def __init__(self, total: int, stream: TextIO, *, label: str = "steps", width: int = 30) -> None:
        self.total, self.stream, self.label, self.width = total, stream, label, width
        self.done = 0
        self._drawn = ""

    def _key(self) -> tuple[int, int]:
        """(bar cells filled, percent): what the line shows besides the count."""
        fraction = self.done / self.total if self.total else 1.0
        return int(fraction * self.width), int(fraction * 100)

    def line(self) -> str:
        filled, percent = self._key()
        bar = "#" * filled + "." * (self.width - filled)
        return f"{self.label} {self.done}/{self.total} [{bar}] {percent:3d}%"

    def advance(self, note: str = "") -> None:
        """One more step done; ``note`` (such as a retry count) is shown after the bar."""
        before = self._key()
        self.done += 1
        if self._key() != before or self.done == self.total:
            self._draw(note)

    def _draw(self, note: str) -> None:
        text = self.line() + (f" {note}" if note else "")
        # pad over a longer previous line, return to the start without a newline
        self.stream.write("\r" + text.ljust(len(self._drawn)))
        self.stream.flush()
        self._drawn = text

    def finish(self) -> None:
        if self._drawn:
            self.stream.write("\n")
            self.stream.flush()
