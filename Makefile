# `make test` and `make bench` set up .venv themselves (only when missing or stale).
# `make bench` runs the default suite and publishes it into results/leaderboard/ (the checkout is left
# as it is); `make publish` is the maintainer's step that rewrites the committed leaderboard/ and the
# findings block of README.md from the results store.
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.shapeuq-installed
JOBS   ?= 2

.PHONY: test test-slow bench publish benchmarks setup clean

$(STAMP): pyproject.toml scripts/setup_venv.sh
	@bash scripts/setup_venv.sh
	@touch $(STAMP)

setup: $(STAMP)

test: $(STAMP)
	$(PY) -m pytest -m "not slow" -q

test-slow: $(STAMP)
	$(PY) -m pytest -m slow -q

# publishes whatever the run stored, then exits with the run's status (3: some cells failed or timed out)
bench: $(STAMP)
	@$(VENV)/bin/shapeuq run default --jobs $(JOBS); rc=$$?; \
	  $(VENV)/bin/shapeuq publish --suite default && exit $$rc

publish: $(STAMP)
	$(VENV)/bin/shapeuq publish --suite default --into-repo

# Speed and memory benchmarks (ratios measured in one run; not part of make test).
benchmarks: $(STAMP)
	$(PY) -m pytest benchmarks/test_metrics_bench.py -q --benchmark-only
	$(PY) benchmarks/bench_datasets.py
	$(PY) benchmarks/bench_atlas.py --atlas default
	$(PY) benchmarks/bench_baselines.py
	$(PY) benchmarks/bench_samplers.py
	$(PY) benchmarks/bench_dense_metric.py --jobs $(JOBS) --write leaderboard/dense-metric.md
	$(PY) benchmarks/bench_compile.py --atlas default

clean:
	rm -rf $(VENV) results .pytest_cache
