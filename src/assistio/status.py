"""The live status line of `assistio run`, redrawn in place a few times a second."""

from __future__ import annotations

import shutil
import sys
from typing import TextIO


class StatusLine:
    """One line rewritten with '\\r' on a terminal; silent elsewhere, so logs stay clean."""

    def __init__(self, stream: TextIO | None = None, *, enabled: bool | None = None) -> None:
        self.stream = stream or sys.stderr
        self.enabled = self.stream.isatty() if enabled is None else enabled
        self._extra: list[str] = []
        self._shown = False

    def show(self, text: str, extra_lines: list[str] | None = None) -> None:
        """Redraw the line (and an optional block above it, e.g. a mode display)."""
        if not self.enabled:
            return
        width = shutil.get_terminal_size((100, 20)).columns
        out = []
        if self._shown and self._extra:
            out.append(f"\x1b[{len(self._extra)}F")  # back up over the previous block
        lines = extra_lines or []
        out.extend(f"\r{line[:width]}\x1b[K\n" for line in lines)
        out.append(f"\r{text[: width - 1]}\x1b[K")
        self._extra = lines
        self.stream.write("".join(out))
        self.stream.flush()
        self._shown = True

    def finish(self) -> None:
        if self.enabled and self._shown:
            self.stream.write("\n")
            self.stream.flush()
        self._shown = False
