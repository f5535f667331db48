# hoikit: `make demo` and `make test` set everything up on a fresh machine, then run.
PY      ?= python3
VENV    := .venv
VPY     := $(VENV)/bin/python
STAMP   := $(VENV)/.installed
OUT     ?= out

.PHONY: setup demo test bench template clean

$(STAMP): pyproject.toml constraints.txt
	test -x $(VPY) || $(PY) -m venv $(VENV)
	$(VPY) -m pip install -q -c constraints.txt -e '.[dev,bench]'
	touch $(STAMP)

setup: $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/hoikit hand demo --out $(OUT)/hand_demo

test: $(STAMP)
	$(VPY) -m pytest -n 2 -q tests

bench: $(STAMP)
	for f in benchmarks/bm_*.py; do echo "== $$f"; $(VPY) $$f || exit 1; done

# Regenerate the built-in hand template asset (deterministic).
template: $(STAMP)
	$(VPY) -m hoikit.hand.template.build

clean:
	rm -rf $(VENV) $(OUT) .pytest_cache
