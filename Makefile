# Two commands do all the set-up: `make lab` and `make test` (each sets up when needed).
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
# .venv/bin first, so a `dot` from graphviz-pure is found by the graphviz package.
export PATH := $(CURDIR)/$(VENV)/bin:$(PATH)

.PHONY: setup lab lint format test test-unit test-integration test-notebooks test-browser test-min test-wheel test-ray bench reproduce people references \
        libraries check-libraries \
        clean-notebooks

setup: $(STAMP)

$(STAMP): requirements.txt pyproject.toml scripts/setup.sh
	bash scripts/setup.sh

# Running as root (containers, this project's machines) needs --allow-root.
ROOT_FLAG := $(if $(filter 0,$(shell id -u)),--allow-root)

# JupyterLab's file browser starts at the repository root (pastel_lite/data/, docs/, README browsable).
lab: setup  ## open JupyterLab on the first notebook (localhost only, with a token)
	$(VENV)/bin/jupyter lab --ip=127.0.0.1 $(ROOT_FLAG) --ServerApp.root_dir=$(CURDIR) \
	  notebooks/00_start_here.ipynb

test: setup lint test-unit test-integration test-notebooks  ## lint, unit and integration tests, doctests, every notebook (quick)

# ruff's linter and formatter (config in pyproject.toml; `make format` applies the formatter).
LINTED := pastel_lite tests benchmarks scripts
lint: setup  ## ruff, the import-layering contracts (.importlinter), and 0 import cycles
	$(VENV)/bin/ruff check $(LINTED)
	$(VENV)/bin/ruff format --check $(LINTED)
	$(VENV)/bin/lint-imports --no-cache
	$(PY) scripts/import_cycles.py

format: setup
	$(VENV)/bin/ruff format $(LINTED)
	$(VENV)/bin/ruff check --fix $(LINTED)

# pytest exits 5 when it collected no test: that is a failure here like any other non-zero exit.
# On both cores (pytest-xdist). Integration tests start processes, a cluster, git or the CLI.
test-unit: setup
	$(PY) -m pytest tests pastel_lite -n 2 -m "not integration"

test-integration: setup
	$(PY) -m pytest tests -n 2 -m integration

test-notebooks: setup
	PASTEL_QUICK=1 PASTEL_HEADLESS=1 $(PY) -m pytest --nbmake -n 2 -p no:randomly notebooks -o addopts="" -q

test-browser: setup  ## click the real labelling widget in headless Chromium
	bash scripts/test_browser.sh

test-min: setup  ## the unit tests on the oldest declared dependency versions (a venv of its own)
	bash scripts/test_min.sh

test-wheel: setup  ## build the wheel, install it in a fresh venv outside the checkout, smoke-test it there
	bash scripts/test_wheel.sh

test-ray: setup  ## the sweep on a local ray instance (installs ray into .venv first: ~90 s, ~330 MB)
	$(PY) -m pip install --quiet "ray>=2.9"
	$(PY) -m pytest tests/ray_backend.py -p no:randomly -q

bench: setup
	for b in benchmarks/*.py; do echo "== $$b"; $(PY) $$b || exit 1; done

reproduce: setup  ## the paper's Tables 2 and 3 and Figure 2, full mode, into the shipped data (a checkout)
	$(PY) -m pastel_lite.experiments all --jobs 2 --out pastel_lite/data/results \
	  --references pastel_lite/data/references

people: setup  ## PASTEL, PASTEL-EQ7, RDPS and VIPER under people who are not Bradley-Terry; PASTEL-FORGET, PASTEL-INFO, PASTEL-LIB, PASTEL-NOLIB (resumable)
	$(PY) -m pastel_lite.experiments people --jobs 2 --out pastel_lite/data/results \
	  --references pastel_lite/data/references

libraries: setup  ## grow the shipped libraries of trees for random preferences (where CartPole runs start; a few minutes)
	$(PY) scripts/make_libraries.py

check-libraries: setup  ## grow the libraries again and check they equal the shipped ones (run by .ci/run)
	$(PY) scripts/make_libraries.py --check

references: setup  ## the strongest reference bounds into the shipped data (hours; resumable: rerun to go on)
	$(PY) -m pastel_lite.strongest_bounds --jobs 2 --hours 2 --out pastel_lite/data/references
	$(PY) -m pastel_lite.person_scores --if-complete --out pastel_lite/data/references \
	  --offer-runs pastel_lite/data/results

clean-notebooks: setup  ## strip outputs before committing
	$(VENV)/bin/jupyter nbconvert --clear-output --inplace notebooks/*.ipynb

readme-results: setup  ## regenerate README.md's results block from pastel_lite/data/results/runs.csv
	$(PY) -m pastel_lite.report readme
