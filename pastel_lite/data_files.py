"""Where the library reads its shipped data, and where it may write: package data and a user cache.

Everything read at run time ships inside the package, in `pastel_lite/data/`: the initial
populations (`populations/`), the libraries of trees grown for random preferences
(`libraries/`), the reference bounds and VIPER trees (`references/`), the committed
results of the full reproduction (`results/`), an example labelling session (`sessions/`) and an
example class of simulated students (`classes/example/`). `shipped(...)` finds them the same way
from a wheel, an sdist or a checkout. The library never writes there on its own: results, caches
and session logs go to a path you pass, or under `user_cache_dir()`.
"""

from __future__ import annotations

import os
import sys
from importlib import resources
from pathlib import Path


def shipped(*parts: str) -> Path:
    """Return the path of the shipped data file or folder `parts` (e.g. `"results", "runs.csv"`).

    The path may not exist (a name the package does not ship); callers say what is missing.
    """
    root = resources.files("pastel_lite") / "data"
    if not isinstance(root, Path):  # e.g. imported from a zip file: the data are not plain files
        raise RuntimeError(
            f"pastel_lite's data are not on the file system ({root}); install the package "
            "with pip (wheels unpack to plain files) instead of importing it from an archive"
        )
    return root.joinpath(*parts)


def user_cache_dir() -> Path:
    """Return pastel-lite's folder for caches that are safe to delete (it may not exist yet).

    `platformdirs.user_cache_dir("pastel-lite")` when platformdirs is installed, else
    `$XDG_CACHE_HOME/pastel-lite` (default `~/.cache/pastel-lite`; `~/Library/Caches` on macOS,
    `%LOCALAPPDATA%` on Windows).
    """
    try:
        import platformdirs
    except ImportError:
        platformdirs = None
    if platformdirs is not None:
        return Path(platformdirs.user_cache_dir("pastel-lite", appauthor=False))
    if sys.platform == "win32" and os.environ.get("LOCALAPPDATA"):
        return Path(os.environ["LOCALAPPDATA"]) / "pastel-lite" / "Cache"
    if sys.platform == "darwin":
        return Path.home() / "Library" / "Caches" / "pastel-lite"
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "pastel-lite"
