PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: venv test demo bench clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e ".[test,bench,video,live,study]"
	$(PY) -c "from coreach.kernels import warm_up; warm_up()"  # compile the numba kernels once
	touch $(STAMP)

venv: $(STAMP)

test: $(STAMP)
	$(PY) -m pytest -q

demo: $(STAMP)
	$(PY) -m coreach.cli demo

bench: $(STAMP)
	@for b in benchmarks/bench_*.py benchmarks/eval_*.py; do \
		[ -f "$$b" ] || continue; \
		echo "== $$b"; \
		$(PY) "$$b" || exit 1; \
	done

clean:
	rm -rf $(VENV) build *.egg-info src/*.egg-info
