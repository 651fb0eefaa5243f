"""Write JupyterLab settings overrides into an environment: no news pop-up, no update check.

Usage: `python scripts/lab_settings.py PREFIX` (PREFIX is the environment's `sys.prefix`, e.g.
`.venv`). Existing overrides are kept; only the notification plugin's two settings are set.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

PLUGIN = "@jupyterlab/apputils-extension:notification"


def write_overrides(prefix: str) -> Path:
    """Merge the quiet-notification settings into PREFIX/share/jupyter/lab/settings/overrides.json."""
    path = Path(prefix) / "share" / "jupyter" / "lab" / "settings" / "overrides.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    settings = json.loads(path.read_text(encoding="utf-8")) if path.is_file() else {}
    settings.setdefault(PLUGIN, {}).update({"fetchNews": "false", "checkForUpdates": False})
    path.write_text(json.dumps(settings, indent=2) + "\n", encoding="utf-8")
    return path


if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit("usage: python scripts/lab_settings.py PREFIX  (e.g. .venv)")
    print(f"lab settings: {write_overrides(sys.argv[1])}")
