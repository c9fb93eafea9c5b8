# agridem: the two set-up commands of the README.
#   make demo   installs agridem into .venv and runs the main job on a small default case
#   make test   installs agridem with its test dependencies into .venv and runs the tests
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
OUT    ?= out/demo

.PHONY: demo test install bench verify clean

$(BIN)/python:
	@$(PYTHON) -m venv $(VENV) 2>/dev/null || { \
	  echo "python3 -m venv failed: installing Debian's python3-venv"; \
	  apt-get update -qq && apt-get install -y -qq python3-venv && $(PYTHON) -m venv $(VENV); }
	$(BIN)/python -m pip install -q --upgrade pip

$(BIN)/agridem: $(BIN)/python pyproject.toml
	$(BIN)/python -m pip install -q -e '.[test]'
	@touch $@

install: $(BIN)/agridem

demo: install
	$(BIN)/agridem paper --quick --out $(OUT)

test: install
	$(BIN)/python -m pytest -q

verify: install
	$(BIN)/agridem verify

bench: install
	$(BIN)/python benchmarks/compare_b1.py

clean:
	rm -rf $(VENV) out build src/*.egg-info
