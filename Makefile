# The two commands of the README. Each bootstraps .venv from nothing.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test lint coverage bench firmware clean

# the compiled loops (setup.py, *.pyx) are built by the editable install: a change rebuilds
# (-qq: pip's and the build backend's notices stay off the terminal; an error still shows)
$(STAMP): pyproject.toml setup.py sim/model/_kernel.pyx $(wildcard sphbench/analysis/_*.pyx)
	@echo "setting up .venv (pip install -e '.[test]': a few minutes the first time)"
	@$(PY) -m venv $(VENV)
	@$(BIN)/pip install -qq --upgrade pip
	@$(BIN)/pip install -qq -e '.[test]'
	@touch $(STAMP)

# a simulated day, its analysis, plots and report: under 60 lines on the terminal (every
# status line is in demo-run.log); `sphbench design` gives the design numbers
demo: $(STAMP)
	@rm -rf demo-run.h5 demo-run.log demo-plots demo-report.html  # a second run starts afresh
	@echo "sphbench acquire --sim --speed max --hours 24 -o demo-run.h5 --quiet"
	@$(BIN)/sphbench acquire --sim --speed max --hours 24 -o demo-run.h5 --quiet
	@echo "sphbench analyze demo-run.h5 --plots demo-plots --report demo-report.html"
	@$(BIN)/sphbench analyze demo-run.h5 --plots demo-plots --report demo-report.html

# the suite runs on both cores (pytest-xdist); tests synchronise on the protocol, never on
# the clock, so a loaded machine makes them slower, not flaky
test: $(STAMP)
	$(BIN)/ruff check sphbench instruments sim tests benchmarks
	$(BIN)/pytest -n 2

# the suite under coverage: every file of sphbench, sim/ and instruments/ by its real path
coverage: $(STAMP)
	$(BIN)/pytest -n 2 --cov --cov-report=term

lint: $(STAMP)
	$(BIN)/ruff check sphbench instruments sim tests benchmarks

bench: $(STAMP)
	$(BIN)/python benchmarks/simulate.py
	$(BIN)/python benchmarks/instruments.py
	$(BIN)/python benchmarks/acquire.py
	$(BIN)/python benchmarks/analyze.py
	$(BIN)/python benchmarks/firmware.py
	$(BIN)/python benchmarks/dashboard.py

firmware:
	$(MAKE) -C firmware
	$(MAKE) -C firmware/harness

clean:
	rm -rf $(VENV) demo-run.h5 demo-run.log demo-plots demo-report.html
