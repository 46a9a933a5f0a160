"""Where rins-cal keeps what it caches between commands: the budget's rows, the IGRF values,
the design moments, the datasets whose meta passed the schema. Nothing but ``os`` and
``pathlib`` is imported, so a command's start-up can ask for the folder at no cost."""
from __future__ import annotations

import os
from pathlib import Path

__all__ = ["cache_dir"]


def cache_dir() -> Path:
    """``$XDG_CACHE_HOME/rins-cal``, or ``~/.cache/rins-cal`` without it (not created here)."""
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "rins-cal"
