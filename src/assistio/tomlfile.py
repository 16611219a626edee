"""TOML text to tables, every failure one `ConfigurationError` line naming the file.

tomllib recurses once per nesting level, so a value nested a few hundred levels deep
raises RecursionError (with thousands of lines of traceback) instead of a syntax error;
both are the file's fault, and both are reported the same way.
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any

from assistio.errors import ConfigurationError


def loads(text: str, source: str | Path) -> dict[str, Any]:
    """The parsed tables of `text`; `source` names it in the error."""
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigurationError(f"{source}: invalid TOML: {exc}") from None
    except RecursionError:
        raise ConfigurationError(f"{source}: invalid TOML: nested too deeply") from None
