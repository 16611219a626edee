"""Port 30003 (secondary interface): URScript programs arrive as text.

The emulator does not interpret URScript; it only cuts the byte stream into programs
by their block structure (`def`/`sec`/`thread`/`if`/`while` ... `end`), as the
controller must before compiling, and hands each one on. Top-level `def` programs
replace the running program, `sec` programs run beside it (and here do nothing), and
a bare statement is a one-line program that replaces (so stops) the running one. The
real port also streams robot state to its clients; the emulator does not.
"""

from __future__ import annotations

import re
import socket
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Literal

__all__ = ["Program", "ProgramSplitter", "serve_scripts"]

_OPEN = re.compile(r"^(def|sec|thread|if|while)\b.*:$")
_TOP = re.compile(r"^(def|sec)\s+(\w+)\s*\(")


@dataclass(frozen=True)
class Program:
    kind: Literal["def", "sec", "statement"]
    name: str
    text: str


def _code(line: str) -> str:
    """The line without its comment and surrounding blanks (strings with # are rare)."""
    return line.split("#", 1)[0].strip()


class ProgramSplitter:
    """Feed text as it arrives; complete programs come out in order."""

    def __init__(self) -> None:
        self._partial = ""
        self._lines: list[str] = []
        self._depth = 0
        self._top: re.Match[str] | None = None

    def feed(self, text: str) -> Iterator[Program]:
        self._partial += text
        *lines, self._partial = self._partial.split("\n")
        for line in lines:
            program = self._line(line.rstrip("\r"))
            if program is not None:
                yield program

    def _line(self, line: str) -> Program | None:
        code = _code(line)
        if self._depth == 0:
            if not code:
                return None
            self._top = _TOP.match(code)
            if self._top is None:
                return Program("statement", "", line + "\n")
            self._lines, self._depth = [line], 1
            return None
        self._lines.append(line)
        if _OPEN.match(code):
            self._depth += 1
        elif code == "end":
            self._depth -= 1
            if self._depth == 0 and self._top is not None:
                kind: Literal["def", "sec"] = "sec" if self._top.group(1) == "sec" else "def"
                return Program(kind, self._top.group(2), "\n".join(self._lines) + "\n")
        return None

    @property
    def incomplete(self) -> bool:
        """True when the stream ended inside a program (it is never run)."""
        return self._depth > 0


def serve_scripts(conn: socket.socket, on_program: Callable[[Program], None]) -> None:
    """Read one client's programs until it closes the connection."""
    splitter = ProgramSplitter()
    while True:
        data = conn.recv(65536)
        if not data:
            return
        for program in splitter.feed(data.decode("utf-8", "replace")):
            on_program(program)
