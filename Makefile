# skelpipe set-up. `make demo` and `make test` install first (idempotent), then run.
PY ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: install demo test bench clean lerobot-check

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
	# lint first (pyproject.toml [tool.ruff]: pyflakes, isort, pyupgrade)
	$(BIN)/ruff check .
	$(BIN)/python -m pytest -q

bench: install
	for b in benchmarks/[a-z]*_*.py; do $(BIN)/python $$b || exit 1; done

# Real LeRobot loads the demo's datasets and a multi-file one (tools/multi_file_dataset.py: several
# meta/episodes, data and video files in several chunks; docs/format.md). lerobot 0.4.4 pins torch < 2.11, and any
# torch but the local 2.13.0 CPU wheel pulls a multi-GB CUDA build, so it gets its own venv:
# torch==2.13.0, then lerobot and torchvision 0.25 (the last with VideoReader, which the pyav backend
# uses) WITHOUT their deps, then only the light deps the dataset loader imports, under a
# constraint that keeps torch at 2.13.0 (pip fails rather than fetch another torch).
LR_VENV ?= .venv-lerobot
LR_STAMP := $(LR_VENV)/.installed

$(LR_STAMP): Makefile
	test -x $(LR_VENV)/bin/python || $(PY) -m venv $(LR_VENV)
	$(LR_VENV)/bin/python -m pip install -q torch==2.13.0
	$(LR_VENV)/bin/python -m pip install -q --no-deps lerobot==0.4.4 torchvision==0.25.0
	echo torch==2.13.0 > $(LR_VENV)/constraints.txt
	$(LR_VENV)/bin/python -m pip install -q -c $(LR_VENV)/constraints.txt "datasets>=4,<5" pillow "av>=15,<16" accelerate
	touch $(LR_STAMP)

lerobot-check: install $(LR_STAMP)
	rm -rf $(LR_VENV)/demo
	$(BIN)/skelpipe demo --out $(LR_VENV)/demo --quiet
	$(BIN)/python tools/multi_file_dataset.py $(LR_VENV)/demo/multi
	$(LR_VENV)/bin/python -W ignore tools/lerobot_check.py $(LR_VENV)/demo/robot $(LR_VENV)/demo/human $(LR_VENV)/demo/multi

clean:
	rm -rf $(VENV) $(LR_VENV) demo_out
