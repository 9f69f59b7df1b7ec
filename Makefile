# The environment is a plain venv in .venv, built from nothing by `make install`.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: install run test lint bench clean agv

install: $(STAMP)

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	# Compile the planner's numba kernels into their on-disk cache now, not on the first plan.
	$(BIN)/python -c 'from trailerplan.planner.plan import warm_up; warm_up()'
	touch $(STAMP)

run: $(STAMP)
	$(BIN)/trailerplan serve --host 127.0.0.1 --port 8000

# The vehicle tests drive a third-party virtual AGV (vda-5050-lib, pinned by its lock file);
# without npm they are skipped, and `make test` says so.
agv:
	@if command -v npm >/dev/null 2>&1; then \
		cd tests/vda5050/agv && npm ci --no-audit --no-fund --loglevel=error; \
	else \
		echo "npm not found: the vehicle tests will be skipped (apt-get install -y nodejs npm)"; \
	fi

test: $(STAMP) agv
	$(BIN)/ruff check trailerplan/__init__.py trailerplan/errors.py trailerplan/_parse.py trailerplan/cli.py kinematics maps planner fleet vda5050 render service tests bench docs
	$(BIN)/mypy
	$(BIN)/python -m pytest -q

bench: $(STAMP)
	$(BIN)/python bench/rollout.py
	$(BIN)/python bench/collision.py
	$(BIN)/python bench/planning.py
	$(BIN)/python bench/trajectory.py
	$(BIN)/python bench/warm.py
	$(BIN)/python bench/service.py
	$(BIN)/python bench/service.py --clients 1 --seconds 30
	$(BIN)/python bench/replicas.py
	$(MAKE) agv
	$(BIN)/python bench/vehicle_link.py
	$(BIN)/python bench/audit.py --sweep
	$(BIN)/python bench/worker_death.py

clean:
	rm -rf $(VENV)
