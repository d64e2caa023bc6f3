# sitemap: survey -> map -> terrain -> layers -> plan.
# `make demo` runs the whole pipeline on sample_scans/; `make test` the tests.
PY      := .venv/bin/python
SITEMAP := .venv/bin/sitemap
SITE    ?= out/sample
SURVEY  ?= sample_scans
DESIGN  ?= sample_scans/design.kml

.PHONY: setup demo test test-fast bench clean sample

setup:
	bash scripts/setup.sh

# The stages as Make rules: each output depends on its inputs.
# `| setup` is order-only: set-up runs first but never makes a stage stale.
$(SITE)/map.laz: $(SURVEY)/gps.csv $(wildcard $(SURVEY)/survey.yaml $(SURVEY)/scans/*) | setup
	$(SITEMAP) register $(SURVEY) --site $(SITE)

$(SITE)/terrain.tif: $(SITE)/map.laz | setup
	$(SITEMAP) rasterize --site $(SITE)

$(SITE)/site.tif: $(SITE)/terrain.tif $(DESIGN) | setup
	$(SITEMAP) layers $(DESIGN) --site $(SITE)

$(SITE)/plan/plan.json: $(SITE)/site.tif | setup
	$(SITEMAP) plan --site $(SITE)

$(SITE)/asdug.tif: $(SITE)/plan/plan.json | setup
	$(SITEMAP) excavate --site $(SITE)

demo: setup
	$(SITEMAP) run $(SURVEY) $(DESIGN) --site $(SITE)

test: setup
	$(PY) -m pytest -n 2 -q

test-fast: setup
	$(PY) -m pytest -n 2 -q -m "not slow"

bench: setup
	$(PY) -m bench

sample: setup
	$(SITEMAP) synth sample_scans --config data/sample_survey.yaml --force

clean:
	rm -rf out .pytest_cache
