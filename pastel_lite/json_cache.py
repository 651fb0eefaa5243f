"""The experiments' JSON caches: `{"settings": ..., "entries": ...}` files, hits only for the same settings.

The VIPER trees (`viper.json`) and the reference bounds (`<env>.json`) are cached this way in a
references folder; the package ships the full reproduction's (`REFERENCES`), which every other
cache folder falls back on for entries computed with the same settings (`load_cache`). A cache is
replaced atomically; an unreadable one warns and is recomputed.
"""

from __future__ import annotations

import json
import warnings
from pathlib import Path

from pastel_lite.atomic_files import write_atomic
from pastel_lite.data_files import shipped
from pastel_lite.tree_formats import loads

REFERENCES = shipped("references")
"""The committed reference bounds and VIPER trees (package data), used for any entry a cache lacks."""


def load_json(path: Path, settings: dict) -> dict:
    """Return the cached entries in `path` if they were computed with `settings`, else `{}`.

    An empty, truncated or otherwise unreadable cache warns and returns `{}`: its entries are recomputed.
    """
    if not path.exists():
        return {}
    try:
        doc = loads(path.read_bytes())
        if not isinstance(doc, dict) or not isinstance(doc.get("entries"), dict):
            raise ValueError('expected an object with "settings" and "entries"')
    except (OSError, ValueError) as e:
        warnings.warn(f"{path}: the cache is unreadable ({e}); its entries will be recomputed", stacklevel=2)
        return {}
    return doc["entries"] if doc.get("settings") == settings else {}


def load_cache(path: Path, settings: dict) -> dict:
    """Return `load_json(path, settings)` over the shipped cache of the same name (read, never written).

    So a fresh cache folder (the user cache, a cluster's scratch folder) reuses every committed
    entry that was computed with `settings`, and computes only the rest.
    """
    fallback = REFERENCES / path.name
    same = fallback.resolve() == Path(path).resolve()
    return {**({} if same else load_json(fallback, settings)), **load_json(path, settings)}


def save_json(path: Path, settings: dict, entries: dict) -> None:
    """Write the cache atomically: a kill leaves the old file or the new one, never a torn one."""
    write_atomic(path, json.dumps(dict(settings=settings, entries=entries), indent=1, sort_keys=True) + "\n")
