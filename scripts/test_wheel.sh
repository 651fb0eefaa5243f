#!/usr/bin/env bash
# `make test-wheel`: build the sdist and, from it, the wheel; install the wheel into a fresh venv
# outside the repository; from a scratch folder run a smoke suite against the installed package
# (shipped data, PASTEL on both envs, a labelling session and its resume, the metric on shipped
# bounds, the experiments CLI, notebook 00 under nbmake); then check that nothing was written
# under the venv's site-packages. pip's cache makes reinstalls quick.
set -euo pipefail
cd "$(dirname "$0")/.."
REPO=$PWD
PYTHON=${PYTHON:-python3}
BUILDER=${BUILDER:-.venv/bin/python}  # has `build` (requirements.txt)
WORK=$(mktemp -d "${TMPDIR:-/tmp}/pastel-wheel.XXXXXX")
trap 'rm -rf "$WORK"' EXIT
start=$SECONDS
step() { echo "test-wheel: $* ($((SECONDS - start)) s)"; }

step "building the sdist and the wheel"
"$BUILDER" -m build --outdir "$WORK/dist" . >"$WORK/build.log" 2>&1 || { cat "$WORK/build.log"; exit 1; }
SDIST=$(ls "$WORK"/dist/*.tar.gz) WHEEL=$(ls "$WORK"/dist/*.whl)
"$BUILDER" - "$SDIST" "$WHEEL" <<'PY'
import sys, tarfile, zipfile
sdist = {n.split("/", 1)[1] for n in tarfile.open(sys.argv[1]).getnames() if "/" in n}
wheel = set(zipfile.ZipFile(sys.argv[2]).namelist())
need_sdist = ["tests/strategies.py", "tests/test_cluster.py", "notebooks/00_start_here.ipynb",
              "pastel_lite/data/results/runs.csv", "MANIFEST.in", "LICENSE"]
need_wheel = ["pastel_lite/data/populations/CartPole-v1.npz", "pastel_lite/data/libraries/CartPole-v1.json",
              "pastel_lite/data/references/viper.json",
              "pastel_lite/data/results/runs.csv", "pastel_lite/data/sessions/example-PotholeWorld-v0.jsonl",
              "pastel_lite/data/classes/example/manifest.json", "pastel_lite/py.typed"]
missing = [n for n in need_sdist if n not in sdist] + [n for n in need_wheel if n not in wheel]
stray = [n for n in wheel if not n.startswith(("pastel_lite/", "pastel_lite-"))
         or n.endswith((".lock", ".tmp", ".log", ".damaged")) or "/quick/" in n]
assert not missing and not stray, f"missing {missing}, unexpected {stray}"
print(f"test-wheel: sdist {len(sdist)} files, wheel {len(wheel)} files")
PY

step "installing the wheel into a fresh venv ($("$PYTHON" --version))"
"$PYTHON" -m venv "$WORK/venv"
VPY=$WORK/venv/bin/python
"$VPY" -m pip install --quiet --disable-pip-version-check "$WHEEL" "pytest>=8,<10" "nbmake>=1.5,<2" \
  >"$WORK/pip.log" 2>&1 || { cat "$WORK/pip.log"; exit 1; }
SITE=$("$VPY" -c "import sysconfig; print(sysconfig.get_paths()['purelib'])")
listing() { (cd "$SITE" && find . -printf '%p %s %T@\n' | sort); }  # every path, size, mtime
listing >"$WORK/site-before.txt"

step "smoke suite from $WORK/run"
mkdir "$WORK/run"
cp notebooks/00_start_here.ipynb "$WORK/run/"
cd "$WORK/run"
# Nothing from the checkout: no repository on the path, caches under the scratch folder.
export PYTHONDONTWRITEBYTECODE=1 XDG_CACHE_HOME="$WORK/cache" MPLCONFIGDIR="$WORK/mpl" PASTEL_QUICK=1
env -u PYTHONPATH "$VPY" - "$REPO" <<'PY'
import sys, time
from pathlib import Path

import numpy as np

import pastel_lite as pl
from pastel_lite import experiments as ex
from pastel_lite.envs import CARTPOLE, ENV_IDS, POTHOLE
from pastel_lite.pastel import PastelConfig, run_pastel
from pastel_lite.population import load_population
from pastel_lite.session import LabelingSession
from pastel_lite.users import SimulatedUser

repo = Path(sys.argv[1]).resolve()
assert repo not in Path(pl.__file__).resolve().parents, f"imported from the checkout: {pl.__file__}"
assert "site-packages" in pl.__file__, pl.__file__
for env_id in ENV_IDS:
    population = load_population(env_id)
    assert len(population) >= 30, population
    t = time.perf_counter()
    user = SimulatedUser(np.array([0.4, 0.2, 0.2, 0.2]), 10.0, np.random.default_rng(0))
    result = run_pastel(env_id, user, PastelConfig(n_queries=3), seed=0)
    assert len(result.history) == 3, result
    print(f"  {env_id}: {len(population)} shipped trees; 3 default-config queries in "
          f"{time.perf_counter() - t:.1f} s")
    library = run_pastel(env_id, user, PastelConfig(n_queries=1, library=True), seed=0)
    assert library.state.n_initial > len(population), library.state
    print(f"  {env_id}: a PASTEL-LIB query from the shipped library's {library.state.n_initial} trees")
log = Path("session.jsonl")
with LabelingSession(POTHOLE, log, seed=0, config=PastelConfig.quick()) as s:
    s.answer("left"), s.answer("right")
with LabelingSession.resume(log) as r:
    assert r.t == 2, r.t
    r.answer("left")
print(f"  LabelingSession: 2 answers, resumed at t=2, answered once more ({log.stat().st_size} bytes)")


def no_reference_eas(*args, **kwargs):
    raise AssertionError("normalized_score should read the shipped bounds, not run the reference EAs")


ex.reference_bounds = no_reference_eas
theta = ex.true_preferences()[17]
score = ex.normalized_score(POTHOLE, theta, load_population(POTHOLE).trees[0])
assert 0.0 <= score <= 1.0, score
print(f"  normalized_score on grid theta 17 from the shipped bounds: {score:.3f}")
PY
"$VPY" -m pastel_lite.experiments figure2 --quick --env PotholeWorld-v0 --n-thetas 1 --no-progress \
  --out "$WORK/run/results" --references "$WORK/run/references" | tail -n 1
test -s "$WORK/run/results/runs.csv" && test -s "$WORK/run/results/table2.md"
"$VPY" -m pytest --nbmake -q -p no:cacheprovider 00_start_here.ipynb 2>&1 | tail -n 1
cd "$REPO"

step "checking site-packages"
listing >"$WORK/site-after.txt"
if ! diff "$WORK/site-before.txt" "$WORK/site-after.txt"; then
  echo "test-wheel: FAILED: the smoke suite wrote under $SITE (diff above)" >&2
  exit 1
fi
step "passed; nothing written under site-packages"
