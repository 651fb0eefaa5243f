"""Grow the shipped libraries in pastel_lite/data/libraries/ (one JSON of trees per env), or check them.

Usage: .venv/bin/python scripts/make_libraries.py [--check] [env_id ...]   (default: every env)

Each env's library is grown with the settings its shipped file records (the defaults,
`library.LibrarySettings()`, for an env without one). `--check` grows them again and exits 1 unless
every tree equals the shipped file's, in order (`make check-libraries`, run by `.ci/run`).
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

from pastel_lite.envs import ENV_IDS
from pastel_lite.experiment_grid import true_preferences
from pastel_lite.library import (
    LibrarySettings,
    build_library,
    library_path,
    library_settings,
    load_library,
    save_library,
)


def main(argv: list[str] | None = None) -> int:
    """Grow (or with `--check`, compare) the library of every env asked for."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="grow again and compare with the shipped files")
    parser.add_argument("envs", nargs="*", metavar="env_id", help=f"default: {' '.join(ENV_IDS)}")
    args = parser.parse_args(argv)
    failed = 0
    for env_id in args.envs or ENV_IDS:
        settings = library_settings(env_id) if library_path(env_id).exists() else LibrarySettings()
        start = time.process_time()
        trees, directions = build_library(env_id, settings)
        seconds = time.process_time() - start
        nearest = np.linalg.norm(directions[:, None] - true_preferences()[None], axis=2).min(axis=1)
        print(
            f"{env_id}: {len(trees)} trees, {len(directions)} directions (nearest true preference "
            f"{nearest.min():.3f} to {nearest.max():.3f} away, median {np.median(nearest):.3f}), "
            f"{seconds:.1f} CPU s",
            flush=True,
        )
        if not args.check:
            save_library(env_id, trees, directions, settings, seconds)
        elif tuple(trees) != load_library(env_id):
            print(f"{env_id}: the shipped library differs from a regrowth with its recorded settings")
            failed += 1
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
