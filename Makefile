# `make test` is the suite's test command (README, .ci/run). It bootstraps .venv like ./ilad-bench.
PYTEST_ARGS ?=
export MS_SKIP_ASSET_DOWNLOAD_PROMPT := 1

.PHONY: test bootstrap test-fast
bootstrap:
	@./scripts/bootstrap.sh

test: bootstrap
	.venv/bin/python -m pytest $(PYTEST_ARGS)

test-fast: bootstrap
	.venv/bin/python -m pytest -m "not slow" $(PYTEST_ARGS)
