# `make test` and `make bench` set up .venv themselves (only when missing or stale).
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.shapeuq-installed
JOBS   ?= 2

.PHONY: test test-slow bench benchmarks setup clean

$(STAMP): pyproject.toml scripts/setup_venv.sh
	@bash scripts/setup_venv.sh
	@touch $(STAMP)

setup: $(STAMP)

test: $(STAMP)
	$(PY) -m pytest -m "not slow" -q

test-slow: $(STAMP)
	$(PY) -m pytest -m slow -q

bench: $(STAMP)
	$(VENV)/bin/shapeuq run default --jobs $(JOBS)
	$(VENV)/bin/shapeuq publish --suite default

benchmarks: $(STAMP)
	$(PY) -m pytest benchmarks -q -p no:randomly --benchmark-only

clean:
	rm -rf $(VENV) results .pytest_cache
