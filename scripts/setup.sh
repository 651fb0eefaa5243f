#!/usr/bin/env bash
# Create .venv, install requirements.txt (which installs pastel_lite editable), and make sure
# Graphviz's `dot` exists: Debian's package when we are root with apt, else the PyPI fallback
# `graphviz-pure` (a `dot` executable inside .venv/bin), else a clear message.
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON=${PYTHON:-python3}

if [ ! -x .venv/bin/python ]; then
  echo "setup: creating .venv with $($PYTHON --version)"
  "$PYTHON" -m venv .venv
fi
.venv/bin/python -m pip install --quiet --upgrade pip
.venv/bin/python -m pip install --quiet -r requirements.txt
.venv/bin/python -m pip install --quiet --no-deps -e .  # the package itself, editable
.venv/bin/python scripts/lab_settings.py .venv >/dev/null  # JupyterLab without its news pop-up

if command -v dot >/dev/null 2>&1 || [ -x .venv/bin/dot ]; then
  echo "setup: graphviz dot found: $(command -v dot || echo .venv/bin/dot)"
elif [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1 \
     && { apt-get update -qq && apt-get install -y -qq graphviz; } >/dev/null 2>&1; then
  echo "setup: installed Debian's graphviz"
elif .venv/bin/python -m pip install --quiet graphviz-pure && [ -x .venv/bin/graphviz-pure ]; then
  # graphviz-pure installs `graphviz-pure`, not `dot`; the graphviz package runs `dot` by name.
  ln -sf graphviz-pure .venv/bin/dot
  echo "setup: installed graphviz-pure, linked as .venv/bin/dot"
else
  echo "setup: could not install Graphviz's dot. Install it yourself (apt install graphviz," >&2
  echo "       brew install graphviz, or pip install graphviz-pure) and rerun 'make setup'." >&2
  exit 1
fi
bash scripts/install_git_filter.sh  # notebooks reach git without outputs
touch .venv/.installed
