# The two README commands. Each sets up .venv on a fresh machine, then runs.
PY ?= python3
VENV := .venv
STAMP := $(VENV)/.installed

.PHONY: demo test install clean

$(STAMP): pyproject.toml
	test -x $(VENV)/bin/python || $(PY) -m venv $(VENV)
	$(VENV)/bin/pip install -q -e '.[test,ray]'
	touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/dronelight demo --text SOS --out out

test: $(STAMP)
	$(VENV)/bin/python -m pytest -q

clean:
	rm -rf out .pytest_cache
