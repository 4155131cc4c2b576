# Two commands a newcomer needs: `make run` and `make test`.
PYTHON ?= $(shell for p in python3.13 python3.12 python3.11 python3; do command -v $$p >/dev/null 2>&1 && $$p -c "import sys; sys.exit(sys.version_info < (3, 11))" 2>/dev/null && { echo $$p; break; }; done)
VENV   ?= .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: run test lint bench clean

$(BIN)/python:
	@command -v $(PYTHON) >/dev/null 2>&1 || { echo "need $(PYTHON) on PATH"; exit 1; }
	$(PYTHON) -m venv $(VENV)

$(STAMP): $(BIN)/python pyproject.toml
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -e '.[test]'
	@touch $(STAMP)

# frischd on its default endpoint tcp/127.0.0.1:7450 (not zenohd's 7447); clients connect
# there by default. zenoh's own logs: RUST_LOG=info make run
run: $(STAMP)
	$(BIN)/frischd --demo

test: $(STAMP)
	$(BIN)/ruff check src estimators service clients wire tests scripts
	$(BIN)/python -m pytest -q -n 2 --dist loadfile

lint: $(STAMP)
	$(BIN)/ruff check src estimators service clients wire tests scripts

bench: $(STAMP)
	$(BIN)/frisch bench

clean:
	rm -rf $(VENV) build *.egg-info
