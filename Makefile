# sitemap: survey -> map -> terrain -> layers -> plan.
# `make demo` runs the whole pipeline on sample_scans/; `make test` the tests.
PY      := .venv/bin/python
SITEMAP := .venv/bin/sitemap
SITE    ?= out/sample
SURVEY  ?= sample_scans
DESIGN  ?= sample_scans/design.kml

.PHONY: setup demo test test-fast lint bench clean sample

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

test: setup lint
	$(PY) -m pytest -n 2 -q

# The linter (ruff, configured in pyproject.toml) runs before the tests.
lint: setup
	$(PY) -m ruff check .
	$(PY) -m ruff format --check .

test-fast: setup lint
	$(PY) -m pytest -n 2 -q -m "not slow"

bench: setup
	$(PY) -m bench

sample: setup
	$(SITEMAP) synth sample_scans --config data/sample_survey.yaml --force

clean:
	rm -rf out .pytest_cache

# -- Batch planning: one site directory under $(OUT) for every site in $(SITES_DIR) --
#   $(SITES_DIR)/NAME/survey        survey directory or bag (or a link to one)
#   $(SITES_DIR)/NAME/design.kml    the design
#   $(SITES_DIR)/NAME/config.yaml   optional: --config of every stage
# `make -j 4 plans` plans them in parallel; `make -k plans` goes on past a failing
# site; `make plans SITES="a b"` picks some. Only stale stages re-run: the stamps
# hold the sha256 of a site's inputs and change only when their content does, and
# a failed stage removes the outputs it leaves stale.
SITES_DIR ?= sites
OUT       ?= out
SITES     ?= $(patsubst $(SITES_DIR)/%/,%,$(wildcard $(SITES_DIR)/*/))
SETUP     ?= setup
site_cfg   = $(if $(wildcard $(SITES_DIR)/$*/config.yaml),--config $(SITES_DIR)/$*/config.yaml)

.PHONY: plans FORCE
# The stages' outputs are chained by pattern rules; keep them (not Make intermediates).
.SECONDARY:

plans: $(foreach s,$(SITES),$(OUT)/$(s)/plan/plan.json)

$(OUT)/%/.survey.sha256: FORCE | $(SETUP)
	@$(SITEMAP) stamp $@ $(SITES_DIR)/$*/survey $(wildcard $(SITES_DIR)/$*/config.yaml)

$(OUT)/%/.design.sha256: FORCE | $(SETUP)
	@$(SITEMAP) stamp $@ $(SITES_DIR)/$*/design.kml $(wildcard $(SITES_DIR)/$*/config.yaml)

$(OUT)/%/map.laz: $(OUT)/%/.survey.sha256
	$(SITEMAP) register $(SITES_DIR)/$*/survey --site $(OUT)/$* $(site_cfg) --quiet

$(OUT)/%/terrain.tif: $(OUT)/%/map.laz
	$(SITEMAP) rasterize --site $(OUT)/$* $(site_cfg) --quiet

$(OUT)/%/site.tif: $(OUT)/%/terrain.tif $(OUT)/%/.design.sha256
	$(SITEMAP) layers $(SITES_DIR)/$*/design.kml --site $(OUT)/$* $(site_cfg) --quiet

$(OUT)/%/plan/plan.json: $(OUT)/%/site.tif
	$(SITEMAP) plan --site $(OUT)/$* $(site_cfg) --quiet

FORCE:
