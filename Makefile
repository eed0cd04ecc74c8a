# skelpipe set-up. `make demo` and `make test` install first (idempotent), then run.
PY ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: install demo test bench clean

install: $(STAMP)

$(STAMP): pyproject.toml requirements/nodeps.txt Makefile
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	# torch first and pinned: the CPU build on the local disk (any other pulls a CUDA build)
	$(BIN)/python -m pip install -q torch==2.13.0
	# the cluster extra too, so the datatrove and Ray executor tests run (tests/cluster)
	$(BIN)/python -m pip install -q -e '.[test,cluster]'
	# packages whose declared deps clash with headless OpenCV: installed without deps (docs/estimators.md)
	$(BIN)/python -m pip install -q --no-deps -r requirements/nodeps.txt
	touch $(STAMP)

demo: install
	$(BIN)/skelpipe demo --out demo_out

test: install
	$(BIN)/python -m pytest -q

bench: install
	for b in benchmarks/[a-z]*_*.py; do $(BIN)/python $$b || exit 1; done

clean:
	rm -rf $(VENV) demo_out
