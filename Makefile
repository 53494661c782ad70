# Two entry points do all the set-up on a fresh machine (see README):
#   make train   install into .venv, then train a policy on the default field and report how it drives
#   make test    install into .venv, then run ruff and the test suite
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

$(STAMP): pyproject.toml constraints.txt
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install -q -c constraints.txt -e ".[dev]"
	touch $(STAMP)

.PHONY: install train test bench
install: $(STAMP)

train: $(STAMP)
	$(BIN)/croprl train

test: $(STAMP)
	$(BIN)/ruff check src tests
	$(BIN)/python -m pytest

bench: $(STAMP)
	$(BIN)/croprl bench
