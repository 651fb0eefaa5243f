#!/usr/bin/env bash
# Click the real labelling widget of notebook 09 in headless Chromium (see scripts/browser_test.py).
# Installs what it needs: Debian's chromium (apt-get, when missing) and the `playwright` Python
# package in .venv. Never `playwright install`: we drive the system browser, no download.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=.venv/bin/python
CHROMIUM=${CHROMIUM:-/usr/bin/chromium}

if [ ! -x "$CHROMIUM" ]; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
    echo "test-browser: installing Debian's chromium"
    apt-get update -qq && apt-get install -y -qq chromium >/dev/null
  else
    echo "test-browser: $CHROMIUM not found; install Chromium (apt install chromium) or set CHROMIUM=/path" >&2
    exit 1
  fi
fi
"$PY" -c "import playwright" 2>/dev/null || "$PY" -m pip install --quiet playwright

# Everything the run writes (notebook copy, Jupyter config and settings, browser profile, log)
# lives in a scratch folder, so the committed notebook never gets outputs saved into it.
WORK=$(mktemp -d)
cp notebooks/09_label_trees_yourself.ipynb "$WORK/"
mkdir -p "$WORK/config/labconfig"
echo '{"disabledExtensions": {"@jupyterlab/apputils-extension:announcements": true}}' \
  > "$WORK/config/labconfig/page_config.json"
PORT=$("$PY" -c "import socket; s = socket.socket(); s.bind(('127.0.0.1', 0)); print(s.getsockname()[1])")
TOKEN=$("$PY" -c "import secrets; print(secrets.token_hex(16))")
export JUPYTER_CONFIG_DIR="$WORK/config" JUPYTERLAB_SETTINGS_DIR="$WORK/settings" \
  JUPYTERLAB_WORKSPACES_DIR="$WORK/workspaces" JUPYTER_RUNTIME_DIR="$WORK/runtime"
# The notebook shows the widget and waits for clicks (PASTEL_HEADLESS=0), on the quick budget, and
# keeps its session logs in the scratch folder.
export PASTEL_QUICK=1 PASTEL_HEADLESS=0 PASTEL_SESSION_DIR="$WORK/sessions"

.venv/bin/jupyter lab --no-browser --allow-root --ip=127.0.0.1 --port="$PORT" \
  --IdentityProvider.token="$TOKEN" --ServerApp.root_dir="$WORK" >"$WORK/lab.log" 2>&1 &
LAB=$!
cleanup() {
  kill "$LAB" 2>/dev/null || true
  wait "$LAB" 2>/dev/null || true
  rm -rf "$WORK"
}
trap cleanup EXIT

if ! "$PY" scripts/browser_test.py --url "http://127.0.0.1:$PORT" --token "$TOKEN" \
    --root "$WORK" --notebook 09_label_trees_yourself.ipynb --sessions "$PASTEL_SESSION_DIR" \
    --chromium "$CHROMIUM" --profile "$WORK/profile" --screenshots benchmarks; then
  echo "test-browser: FAILED; JupyterLab's log:" >&2
  tail -n 40 "$WORK/lab.log" >&2
  exit 1
fi
