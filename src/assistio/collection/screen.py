"""The terminal UI of the collection task (Fig. 3): prompts, countdown, dot, feedback.

`render` turns a `TaskView` into lines of text (pure, so it is tested without a
terminal); `AnsiScreen` redraws them in place on the alternate screen with plain
ANSI codes, which every terminal emulator understands, without curses' key handling.
"""

from __future__ import annotations

import sys
from typing import TextIO

from assistio.collection.task import Phase, Stage, TaskView
from assistio.filters.threshold_map import Thresholds
from assistio.messages import SipPuff

_CELL = 13  # width of one prompt box
_BLUE, _RED, _GREEN, _BOLD, _DIM, _OFF = "34", "31", "32", "1", "2", "0"
_DOT = "●"
Segment = tuple[str, str]  # text, ANSI style ("" for plain)


def _style(segments: list[Segment], color: bool) -> str:
    if not color:
        return "".join(text for text, _ in segments)
    return "".join(f"\x1b[{s}m{text}\x1b[0m" if s else text for text, s in segments)


def _name(action: SipPuff) -> str:
    return action.value.replace("-", " ").upper()


def _status(view: TaskView) -> str:
    stage, left = view.stage, view.remaining_s
    if stage is Stage.COUNTDOWN:
        return f"Get ready: {left:.0f}"
    if stage is Stage.PROMPT and view.prompts is not None and view.active is not None:
        action = view.prompts[view.active]
        if action == SipPuff.NULL:
            return "NULL: stay at rest until the dot arrives"
        if action.value.startswith("hard"):
            return f"{_name(action)}: issue it once"
        return f"{_name(action)}: hold it while the dot crosses"
    if stage is Stage.GAP:
        return "Relax"
    if stage is Stage.BREAK:
        return f"Break: {left:.0f} s (breathe normally)"
    if stage is Stage.HANDOVER:
        return f"Practice over. Collection starts in {left:.0f} s, without the pressure dot"
    return "Done. Thank you!"


def _prompt_row(view: TaskView, width: int) -> tuple[list[Segment], list[Segment]]:
    """Each box followed by its channel, the dot in the channel it is crossing; countdowns below."""
    assert view.prompts is not None
    channel = max(5, (width - 3 * _CELL) // 3)
    row: list[Segment] = []
    below: list[Segment] = []
    for k, action in enumerate(view.prompts):
        done = view.completed[k]
        style = _BOLD if k == view.active else (_GREEN if done else (_RED if done is False else ""))
        row.append((f"[{_name(action):^{_CELL - 2}}]", style))
        fraction = view.dot - k
        if 0 <= fraction < 1 or (k == 2 and fraction >= 1):
            at = round(min(fraction, 1.0) * (channel - 1))
            row += [("─" * at, ""), (_DOT, _BLUE), ("─" * (channel - 1 - at), "")]
        else:
            row.append(("─" * channel, ""))
        mark = ""
        if k == view.active:
            mark = f"{view.remaining_s:4.1f} s"
        elif done is not None:
            mark = "done" if done else "missed"
        below += [(f"{mark:^{_CELL}}", _DIM if done is not None else ""), (" " * channel, "")]
    return row, below


def _feedback_bar(pressure: float, thresholds: Thresholds, width: int) -> list[Segment]:
    """Puff left, sip right; '=' hard, ' ' dead band, '-' soft, '|' thresholds."""
    n = max(21, width - 12) | 1
    half = n // 2

    def column(p: float) -> int:
        return half + round(max(-1.0, min(1.0, p)) * half)

    cells = []
    for i in range(n):
        m = abs(i - half) / half
        cells.append("=" if m >= thresholds.hard_min else (" " if m > thresholds.soft_max else "-"))
    for edge in (thresholds.soft_max, thresholds.hard_min):
        cells[column(edge)] = cells[column(-edge)] = "|"
    cells[half] = "0"
    at = column(pressure)
    return [
        ("puff ", ""),
        ("".join(cells[:at]), _DIM),
        (_DOT, _RED),
        ("".join(cells[at + 1 :]), _DIM),
        (" sip", ""),
    ]


def render(
    view: TaskView, thresholds: Thresholds, *, width: int = 78, color: bool = False
) -> list[str]:
    """The screen for one moment; raw-pressure feedback only while practising."""
    if view.phase is Phase.FAMILIARISATION:
        title = f"Practice (with pressure feedback), set {view.set_number}"
    elif view.phase is Phase.COLLECTION:
        title = f"Data collection, set {view.set_number} of {view.set_count}"
    else:
        title = "Rest"
    lines = [_style([(title, _BOLD)], color), ""]
    if view.prompts is not None:
        row, below = _prompt_row(view, width)
        lines += [_style(row, color), _style(below, color)]
    else:
        lines += ["", ""]
    lines += ["", _status(view), ""]
    if view.feedback is not None:
        lines.append(_style(_feedback_bar(view.feedback, thresholds, width), color))
    return lines


class AnsiScreen:
    """Redraws the rendered lines in place; restores the terminal on close."""

    def __init__(self, stream: TextIO | None = None, *, color: bool | None = None) -> None:
        self.stream = stream or sys.stdout
        self.color = self.stream.isatty() if color is None else color
        self._open = False

    def draw(self, lines: list[str]) -> None:
        if not self._open:
            self.stream.write("\x1b[?1049h\x1b[?25l")  # alternate screen, hide cursor
            self._open = True
        self.stream.write("\x1b[H" + "".join(f"{line}\x1b[K\n" for line in lines) + "\x1b[J")
        self.stream.flush()

    def close(self) -> None:
        if self._open:
            self.stream.write("\x1b[?25h\x1b[?1049l")
            self.stream.flush()
            self._open = False
