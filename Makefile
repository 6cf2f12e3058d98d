# One-command set-up: `make run` and `make test` each create .venv and install first.
PYTHON ?= python3
VENV   ?= .venv
TORCH  ?= torch==2.13.0
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
# apt-get as root, else through sudo (non-interactive) where there is one.
APT    := $(if $(filter 0,$(shell id -u)),apt-get,sudo -n apt-get)

.PHONY: install run test lint format bench clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -c "import torch" 2>/dev/null || $(BIN)/pip install -q "$(TORCH)"
	$(BIN)/pip install -q -e ".[test]"
	@# The teleop page's browser tests drive Debian's chromium; without apt they skip.
	command -v chromium >/dev/null && command -v chromedriver >/dev/null || \
	  ( $(APT) update -qq && DEBIAN_FRONTEND=noninteractive $(APT) install -y -qq chromium chromium-driver ) >/dev/null 2>&1 || \
	  echo "note: chromium / chromium-driver not installed: the browser tests will skip"
	touch $(STAMP)

install: $(STAMP)

run: $(STAMP)
	$(BIN)/pirlnav quickstart

test: $(STAMP)
	$(BIN)/python -m pytest

# What CI checks before the tests: the formatter's layout and the linter's rules (pyproject).
lint: $(STAMP)
	$(BIN)/ruff format --check src tests bench
	$(BIN)/ruff check src tests bench

format: $(STAMP)
	$(BIN)/ruff format src tests bench
	$(BIN)/ruff check --fix src tests bench

bench: $(STAMP)
	$(BIN)/python bench/sim_throughput.py

clean:
	rm -rf $(VENV) data
