# trajdb — every target makes .venv first if it is missing, so a fresh clone needs nothing else.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: all venv test test-all bench database surrogate stochastic figures docs clean

all: test

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test]'
	touch $(STAMP)

venv: $(STAMP)

# The suite runs in TEST_WORKERS processes (pytest-xdist; TEST_WORKERS=0 runs it in this process).
# test-all runs in one process: its slow cases send real signals and time them.
TEST_WORKERS ?= 2

test: $(STAMP)
	$(PY) -m pytest -q -n $(TEST_WORKERS)

test-all: $(STAMP)
	$(PY) -m pytest -q -m ''

bench: $(STAMP)
	$(PY) benchmarks/run.py

# The main job: the Table 2.1 database with the thesis's method (newmark, bilinear rule), and the
# dense surrogate database the samplers (trajdb des, trajdb genealogy) query by default.
# Rebuilt when a grid changes; an interrupted build resumes from data/<name>.nc.parts/.
database: data/table21.nc data/surrogate.nc

data/table21.nc: pipelines/table21.toml | $(STAMP)
	$(VENV)/bin/trajdb build --grid pipelines/table21.toml --out data/table21.nc --overwrite

# The dense surrogate database for the lookup (issue 4), at two z0: adaptive build, 9.3 CPU-minutes, 294 MB (15 min
# wall on 2 shared cores at load 4-6)
# (part of `make database`).
surrogate: data/surrogate.nc

data/surrogate.nc: pipelines/surrogate.toml | $(STAMP)
	$(VENV)/bin/trajdb build --grid pipelines/surrogate.toml --out data/surrogate.nc --method adaptive --overwrite

# The stochastic database (turbulent flights, d = 242 um; trajdb.stochastic_db): not part of `make database`
# (11.5 min on 2 shared cores, ~3 min of CPU per core: README "Stochastic database"); resumes from
# data/stochastic.nc.parts/.
stochastic: data/stochastic.nc

data/stochastic.nc: pipelines/stochastic.toml | $(STAMP)
	$(VENV)/bin/trajdb build --grid pipelines/stochastic.toml --out data/stochastic.nc --workers 2 --overwrite

# Figures of Chapters 2, 4 and 5 (Chapter 2 reads the Table 2.1 database; Chapter 5's
# genealogy and discrete-event studies query the surrogate database), then the wind-feedback
# studies: steady states over u* and the comparison with ../shared/reference/experiments.json, the
# impact calibration, and the calibrated preset (and the Q-only one) against the same measurements.
figures: data/table21.nc data/surrogate.nc | $(STAMP)
	$(VENV)/bin/trajdb figures chapter2 --database data/table21.nc --out figures/chapter2
	$(VENV)/bin/trajdb figures chapter4 --out figures/chapter4
	$(VENV)/bin/trajdb figures chapter5 --database data/surrogate.nc --out figures/chapter5 --quiet
	$(VENV)/bin/trajdb figures feedback --out figures/feedback --workers 2 --quiet
	$(VENV)/bin/trajdb figures validation --out figures/validation_flux --workers 2 --quiet
	$(VENV)/bin/trajdb figures impact --out figures/impact
	$(VENV)/bin/trajdb figures map --database data/surrogate.nc --out figures/map --workers 2 --quiet
	$(VENV)/bin/trajdb figures fluxmap --out figures/fluxmap --workers 2 --quiet
	$(VENV)/bin/trajdb figures validation --config pipelines/calibrated/creyssels242.toml --out figures/validation_calibrated --workers 2 --quiet
	$(VENV)/bin/trajdb figures validation --config pipelines/calibrated/creyssels242_qonly.toml --out figures/validation_qonly --workers 2 --quiet
	$(VENV)/bin/trajdb figures thresholds --config pipelines/calibrated/creyssels242.toml --out figures/thresholds --workers 2 --quiet
	$(VENV)/bin/trajdb figures planets --out figures/planets --workers 2 --quiet   # cached: reruns only a planet whose preset changed

clean:
	rm -rf $(VENV) .pytest_cache .hypothesis

# The documentation site (Sphinx + myst-nb; docs/about_docs.md says why): API reference, concept pages and the
# tutorials, executed at build time and cached in docs/_build/.jupyter_cache.  Warnings are errors.
# The tutorials query data/surrogate.nc, so the databases come first.
DOCS_STAMP := $(VENV)/.docs-installed

$(DOCS_STAMP): pyproject.toml | $(STAMP)
	$(PY) -m pip install --quiet -e '.[docs]'
	touch $(DOCS_STAMP)

docs: $(DOCS_STAMP) data/table21.nc data/surrogate.nc
	$(VENV)/bin/sphinx-build -W --keep-going -q -b html docs docs/_build/html
