# Every target creates the virtual environment on first use and installs the project into it.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

CHROMIUM := /usr/bin/chromium

.PHONY: demo test lint bench clean browser docs-screenshot

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

# The web console's tests drive Debian's chromium headless (never a browser build of
# Playwright's own): installed once, when missing; sudo only when not root.
browser:
	@test -x $(CHROMIUM) || { sudo=$$([ "$$(id -u)" -eq 0 ] || echo sudo); \
	  $$sudo apt-get update -qq && \
	  $$sudo apt-get install -y -qq --no-install-recommends chromium; }

demo: $(STAMP)
	$(BIN)/swarm up paper-2 --out runs/demo

# pytest exits 5 when it collected no test: a failure here, never a pass. Two workers
# (pytest-xdist): most of a whole-system test's time is waiting on real time, and the
# groups of tests/conftest.py keep shared flights and costly fixtures on one worker.
test: $(STAMP) browser
	$(BIN)/python -m pytest -n 2 --dist loadgroup; status=$$?; \
	if [ $$status -eq 5 ]; then echo "make test: pytest collected no tests" >&2; exit 1; fi; \
	exit $$status

lint: $(STAMP)
	$(BIN)/ruff check gcs vehicle_link estimator sim_vehicle tests bench docs
	$(BIN)/ruff format --check gcs vehicle_link estimator sim_vehicle tests bench docs
	$(BIN)/mypy

bench: $(STAMP) browser
	$(BIN)/python bench/run.py
	$(BIN)/python bench/bus_encoding.py
	$(BIN)/python bench/agent_step.py
	$(BIN)/python -m bench.agent_fleet
	$(BIN)/python -m bench.mavlink_reader
	$(BIN)/python -m sim_vehicle.bench
	$(BIN)/python bench/emulator_sockets.py
	$(BIN)/python -m bench.fusion
	$(BIN)/python -m bench.gcs_load
	$(BIN)/python -m bench.latency
	$(BIN)/python -m bench.startup
	$(BIN)/python -m bench.web_console

# The web console's picture in docs/, taken during a real flight by its browser test.
docs-screenshot: $(STAMP) browser
	WEB_CONSOLE_SCREENSHOT=docs/web-console.png $(BIN)/python -m pytest -q \
	  tests/gcs/test_web_flight.py

clean:
	rm -rf $(VENV) runs build *.egg-info
