"""assistio: drive robot arms from assistive interfaces, safely.

Interfaces, filters and arms are plugins found through entry points; a pipeline
connects them through a fixed-rate loop that ends in a safety stage.
"""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("assistio")
except PackageNotFoundError:  # a source checkout on sys.path
    __version__ = "0.0.0+source"

__all__ = ["__version__"]
