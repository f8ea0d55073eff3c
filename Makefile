# Two set-up commands: `make demo` (the main job) and `make test` (every test).
# Each first checks the Debian packages of its group (tools/system-deps.sh: installs the missing
# ones as root, else prints the apt-get command), then creates .venv and installs udssc into it.
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
EXTRAS ?= test,plot,sim,desk,cluster
STAMP  := $(VENV)/.installed-$(shell echo '$(EXTRAS)' | tr ',' '-')
DEMO_ARGS ?=

.PHONY: all demo test lint typecheck pytest bench native system-deps-demo system-deps-test clean

all: test

# Explicit rules: GNU make never applies a pattern rule to a .PHONY target.
system-deps-demo:
	@PYTHON=$(PYTHON) bash tools/system-deps.sh demo

system-deps-test:
	@PYTHON=$(PYTHON) bash tools/system-deps.sh test

# Re-installs whenever pyproject.toml changes. A venv left without pip by an earlier failure
# (python3-venv missing) is created again.
$(STAMP): pyproject.toml
	@$(BIN)/python -m pip --version >/dev/null 2>&1 || $(PYTHON) -m venv --clear $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -e '.[$(EXTRAS)]'
	@$(BIN)/python tools/build_native.py --if-possible
	@touch $@

demo: system-deps-demo
	@$(MAKE) --no-print-directory $(STAMP)
	$(BIN)/udssc demo $(DEMO_ARGS)

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

typecheck: $(STAMP)
	$(BIN)/mypy

pytest: $(STAMP)
	$(BIN)/python -m pytest

test: system-deps-test
	@$(MAKE) --no-print-directory lint typecheck
	@$(MAKE) --no-print-directory pytest

bench: system-deps-test
	@$(MAKE) --no-print-directory $(STAMP)
	$(BIN)/python bench/run_all.py

# The client's 50 Hz path compiled with mypyc (docs/native.md); the install above does it too
# where mypyc, a C compiler and the Python headers are present. Run it again after editing a module
# of cav_client: until then the client runs its Python sources.
native: $(STAMP)
	$(BIN)/python tools/build_native.py

clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache .mypy_cache .ruff_cache
	rm -f cav_client/*.so cav_client/native-build.json
