# One entry point for everything: each target first builds .venv from the lock file.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test bench lint soak fmt clean lock

$(STAMP): requirements.lock pyproject.toml
	@test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q --disable-pip-version-check --require-hashes -r requirements.lock
	$(BIN)/python -m pip install -q --disable-pip-version-check --no-deps --no-build-isolation -e .
	@# byte-compile our packages as pip does for installed ones: with PYTHONDONTWRITEBYTECODE set
	@# every start would compile them again (0.14 s of a restart)
	$(BIN)/python -m compileall -q protocol replay service
	@touch $(STAMP)

venv: $(STAMP)

demo: $(STAMP)
	$(BIN)/somtrack demo

# protocol/ must keep 100 % branch coverage from its own tests; then the whole suite runs.
test: $(STAMP)
	$(BIN)/python -m coverage run --data-file=.coverage.protocol --branch --source=protocol -m pytest -q -p no:cacheprovider tests/protocol
	$(BIN)/python -m coverage report --data-file=.coverage.protocol --fail-under=100
	$(BIN)/python -m pytest -q

bench: $(STAMP)
	$(BIN)/python -m bench

soak: $(STAMP)
	$(BIN)/python -m bench.soak

lint: $(STAMP)
	$(BIN)/ruff format --check .
	$(BIN)/ruff check .
	$(BIN)/mypy

fmt: $(STAMP)
	$(BIN)/ruff format .
	$(BIN)/ruff check --fix .

# Regenerate the lock after changing dependencies in pyproject.toml.
lock:
	$(PY) -m pip install -q uv
	$(PY) -m uv pip compile pyproject.toml --extra dev --python-version 3.11 --generate-hashes -o requirements.lock

clean:
	rm -rf $(VENV) .pytest_cache .mypy_cache .ruff_cache

# --- viewer front-end (issue 7): three.js from the npm registry, copied next to the page. ------
# service/viewer/vendor/ is served as /static/vendor/ and is package data, so a wheel built after
# `make venv` carries it too. Not committed (service/viewer/.gitignore).
VENDOR := service/viewer/vendor
$(VENDOR)/.copied: node_modules/.installed
	mkdir -p $(VENDOR)/addons/controls
	cp node_modules/three/build/three.module.js node_modules/three/build/three.core.js $(VENDOR)/
	cp node_modules/three/examples/jsm/controls/OrbitControls.js $(VENDOR)/addons/controls/
	cp node_modules/three/LICENSE $(VENDOR)/THREE-LICENSE
	@touch $@

node_modules/.installed: package-lock.json package.json
	npm ci --no-audit --no-fund --loglevel=error
	@touch $@

$(STAMP): $(VENDOR)/.copied

viewer: $(VENDOR)/.copied
.PHONY: viewer
