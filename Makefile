# Two entry points (see README): `make demo` and `make test`. Both create the
# virtual environment in .venv on first use (Python 3.12 preferred, see scripts/find-python).
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed-stamp

.PHONY: demo test gallery bench clean-venv

$(STAMP): pyproject.toml
	test -x $(PY) || $$(scripts/find-python) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test]'
	touch $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/granjax demo --output results/demo

test: $(STAMP)
	$(PY) -m pytest -n 2 -q

gallery: $(STAMP)
	$(VENV)/bin/granjax run all --quick --output results/gallery

clean-venv:
	rm -rf $(VENV)

# The README's gallery: the quick figures, then small copies of their PNGs in docs/figures (committed).
.PHONY: figures
figures: $(STAMP)
	$(VENV)/bin/granjax run all --quick --output results/gallery
	$(PY) -m granjax.paper.docs thumbnails results/gallery docs/figures
