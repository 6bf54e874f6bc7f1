# trajdb — every target makes .venv first if it is missing, so a fresh clone needs nothing else.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: all venv test test-all bench database surrogate figures clean

all: test

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test]'
	touch $(STAMP)

venv: $(STAMP)

test: $(STAMP)
	$(PY) -m pytest -q

test-all: $(STAMP)
	$(PY) -m pytest -q -m ''

bench: $(STAMP)
	$(PY) benchmarks/run.py

# The main job: the Table 2.1 database with the thesis's method (newmark, bilinear rule).
# Rebuilt when the grid changes; an interrupted build resumes from data/table21.nc.parts/.
database: data/table21.nc

data/table21.nc: pipelines/table21.toml | $(STAMP)
	$(VENV)/bin/trajdb build --grid pipelines/table21.toml --out data/table21.nc --overwrite

# The dense surrogate database for the lookup (issue 4): adaptive build, ~2 min on 2 cores.
surrogate: data/surrogate.nc

data/surrogate.nc: pipelines/surrogate.toml | $(STAMP)
	$(VENV)/bin/trajdb build --grid pipelines/surrogate.toml --out data/surrogate.nc --method adaptive --overwrite

# Figures of the chapters implemented so far (Chapter 2 needs the database).
figures: data/table21.nc | $(STAMP)
	$(VENV)/bin/trajdb figures chapter2 --database data/table21.nc --out figures/chapter2
	$(VENV)/bin/trajdb figures chapter4 --out figures/chapter4

clean:
	rm -rf $(VENV) .pytest_cache .hypothesis
