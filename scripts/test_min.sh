#!/usr/bin/env bash
# The unit tests on the oldest versions the package declares (pyproject.toml's floors), in a
# venv of their own (.venv-min), against this checkout. Keeps the floors honest.
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON=${PYTHON:-python3}
VENV=.venv-min
# Derived from pyproject.toml's `dependencies` and the `dask` extra (tests/test_cluster.py): every ">="
# floor pinned with "==".
PINS=$("$PYTHON" - <<'PY'
import re, tomllib
project = tomllib.load(open("pyproject.toml", "rb"))["project"]
deps = project["dependencies"] + project["optional-dependencies"]["dask"]
pins = []
for dep in deps:
    name, floor = re.match(r"([A-Za-z0-9_.\-\[\]]+)\s*>=\s*([0-9.]+)", dep).groups()
    pins.append(f"{name}=={floor}")
print(" ".join(pins))
PY
)
echo "test-min: $PINS"
[ -x "$VENV/bin/python" ] || "$PYTHON" -m venv "$VENV"
"$VENV/bin/python" -m pip install --quiet --upgrade pip
"$VENV/bin/python" -m pip install --quiet $PINS "pytest==8.0.0" "hypothesis==6.100.0" "import-linter>=2.1,<3"
"$VENV/bin/python" -m pip install --quiet --no-deps --no-build-isolation -e . 2>/dev/null \
  || "$VENV/bin/python" -m pip install --quiet --no-deps -e .
"$VENV/bin/python" -m pip list --format=freeze | grep -iE "^(numpy|scipy|gymnasium|scikit-learn|matplotlib|graphviz|ipywidgets|tqdm|joblib|dask|distributed)==" 
# Notebook, browser and packaging tests need the full stack; everything else runs here.
"$VENV/bin/python" -m pytest tests pastel_lite -q -p no:cacheprovider \
  -W "ignore::DeprecationWarning" --ignore=tests/test_notebooks_clean.py
