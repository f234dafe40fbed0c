# Every target creates the virtual environment on first use and installs the project into it.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: demo test lint bench clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/swarm up paper-2 --out runs/demo

# pytest exits 5 when it collected no test: a failure here, never a pass.
test: $(STAMP)
	$(BIN)/python -m pytest; status=$$?; \
	if [ $$status -eq 5 ]; then echo "make test: pytest collected no tests" >&2; exit 1; fi; \
	exit $$status

lint: $(STAMP)
	$(BIN)/ruff check gcs vehicle_link estimator sim_vehicle tests bench docs
	$(BIN)/ruff format --check gcs vehicle_link estimator sim_vehicle tests bench docs
	$(BIN)/mypy

bench: $(STAMP)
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

clean:
	rm -rf $(VENV) runs build *.egg-info
