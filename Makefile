# make quickstart / make test install what they need (once per change of pyproject.toml),
# then run. PYTHON=... picks the interpreter (a virtualenv's, say).
PYTHON ?= python
# One stamp per interpreter, so switching PYTHON installs into the new one.
STAMP := .make/installed-$(shell $(PYTHON) -c "import sys, hashlib; print(hashlib.sha1(sys.executable.encode()).hexdigest()[:12])")

.PHONY: install quickstart demo test test-all lint format strip-notebooks bench clean

$(STAMP): pyproject.toml
	$(PYTHON) -m pip install -e ".[dev]"
	@mkdir -p $(dir $(STAMP)) && touch $(STAMP)

install: $(STAMP)

quickstart: $(STAMP)
	$(PYTHON) train.py experiment=quickstart

# The demo page over the newest quickstart run's prior (python demo.py ckpt=... for another).
demo: $(STAMP)
	$(PYTHON) demo.py

test: $(STAMP)
	WANDB_MODE=disabled $(PYTHON) -m pytest --durations=25

test-all: $(STAMP)
	WANDB_MODE=disabled $(PYTHON) -m pytest -m "slow or not slow"

# lint-imports of $(PYTHON)'s environment: the layer contracts of pyproject.toml
LINT_IMPORTS := $(PYTHON) -c "from importlinter.cli import lint_imports_command; lint_imports_command()"

lint: $(STAMP)
	$(PYTHON) -m ruff check .
	$(PYTHON) -m ruff format --check .
	$(LINT_IMPORTS) --no-logo
	$(PYTHON) -m posegpt.utils.strip_notebooks --check notebooks/*.ipynb

format: $(STAMP)
	$(PYTHON) -m ruff check --fix .
	$(PYTHON) -m ruff format .

# Notebooks are committed without outputs: run this before committing one you ran.
strip-notebooks: $(STAMP)
	$(PYTHON) -m posegpt.utils.strip_notebooks notebooks/*.ipynb

bench: $(STAMP)
	$(PYTHON) benchmarks/classifier_synthetic.py

clean:
	rm -rf .make .cache logs outputs multirun .pytest_cache .ruff_cache
