#!/usr/bin/env bash
# Install nbstripout as this checkout's git filter for notebooks, so `git add` stores them without
# outputs while the working files keep whatever JupyterLab saved. Idempotent; does nothing (and
# succeeds) outside a git checkout or without git.
#   usage: scripts/install_git_filter.sh [REPO_DIR]    (default: the repository holding this script)
#   NBSTRIPOUT_PYTHON: the Python that has nbstripout (default: REPO_DIR/.venv/bin/python)
set -euo pipefail
REPO=$(cd "${1:-$(dirname "$0")/..}" && pwd)
PYTHON=${NBSTRIPOUT_PYTHON:-$REPO/.venv/bin/python}

if ! command -v git >/dev/null 2>&1 || ! git -C "$REPO" rev-parse --is-inside-work-tree >/dev/null 2>&1; then
  echo "setup: not a git checkout, no notebook filter needed"
  exit 0
fi
# nbstripout --install writes the filter and the attributes (.git/info/attributes, not committed)
# and is idempotent; the clean command is then replaced to keep the cell ids the notebooks carry
# (so a notebook without outputs passes through byte for byte) and to drop the kernel's
# language_info (the Python version of whoever ran it last).
(cd "$REPO" && "$PYTHON" -m nbstripout --install --python "$PYTHON")
STRIP="\"$PYTHON\" -m nbstripout --keep-id --extra-keys metadata.language_info"
git -C "$REPO" config filter.nbstripout.clean "$STRIP"
git -C "$REPO" config diff.ipynb.textconv "$STRIP -t"
echo "setup: notebooks pass through nbstripout on git add (outputs stay in your working files)"
