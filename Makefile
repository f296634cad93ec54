# show3d-kit: every stage of the research and submission loop as a file target.
# The same targets run on a real SHOW3D mirror: name it with the variables, e.g.
#   make data MIRROR=/data/show3d MANIFEST=/data/train_manifest_202607.jsonl MESHES=/data/objects
# `make help` lists the targets.

SHELL := /bin/bash
.DEFAULT_GOAL := help

PYTHON    ?= python3
VENV      ?= .venv
PY        := $(VENV)/bin/python
KIT       := $(VENV)/bin/show3d-kit

OUT       ?= work
MIRROR    ?= $(OUT)/mirror
MANIFEST  ?= $(MIRROR)/train_manifest.jsonl
TEST_MANIFEST ?= $(MIRROR)/test_manifest.jsonl
MESHES    ?= $(MIRROR)/objects
SEED      ?= 0
# Sampling rate: the official baseline's 10 fps on a real mirror; 30 fps on the synthetic
# default, so that its few recordings give the tiny CPU models enough training targets.
FPS       ?= $(if $(filter $(OUT)/mirror,$(MIRROR)),30,10)
VIEW_RULE ?= headset0
WORKERS   ?= 2
SCALE     ?= smoke
# The frame store follows SCALE: its frame size and format are pipelines/store.toml (why
# 256 px npy for smoke, 512x512 jpeg for full), the file `show3d-kit rehearse` reads too.
# STORE_SIZE: a longest side (256: the aspect kept) or an exact WxH (512x512);
# STORE_FORMAT=png for lossless.
store_scale = $(if $(filter full,$(SCALE)),full,smoke)
store_setting = $(shell $(PYTHON) -c 'import tomllib; print(tomllib.load(open("pipelines/store.toml", "rb"))["$(store_scale)"]["$(1)"])')
STORE_SIZE ?= $(shell $(PYTHON) -c 'import tomllib; s = tomllib.load(open("pipelines/store.toml", "rb"))["$(store_scale)"]; print("x".join(map(str, s["size_px"])) if "size_px" in s else s["max_side_px"])')
STORE_FORMAT ?= $(call store_setting,format)
store_size_args = $(if $(findstring x,$(STORE_SIZE)),--size,--max-side) $(STORE_SIZE)
ifdef MAX_SIDE
$(error MAX_SIDE is now STORE_SIZE (a longest side, 640, or WxH, 512x512): MAX_SIDE would be ignored)
endif
STORE_DIR ?= $(OUT)/store$(if $(filter full,$(SCALE)),_full)
# Backbone weights of train-all (local files): WEIGHTS for the four DINOv3 rows, RESNET_WEIGHTS
# for the official row; SCALE=full refuses to train without them unless ALLOW_RANDOM_INIT=1.
WEIGHTS   ?=
RESNET_WEIGHTS ?=
ALLOW_RANDOM_INIT ?=
SUBMISSION ?= submissions/jssr_ensemble.zip
SYSTEM_A  ?= full_jssr
SYSTEM_B  ?= twoview_endpoints
MIN_OBJECT_TARGETS ?= 40
# FORCE=1: redo runs made for another request (other SCALE, configs, data) instead of refusing.
FORCE     ?=
# LAUNCHER=slurm|local: train-all's rows, finetune's experts and science's seeds as jobs
# (show3d_kit/launch/, the `cluster` extra; docs/training.md "On a SLURM cluster"), each with
# GPUS_PER_JOB GPUs (several: torchrun inside the job) and TIME_LIMIT_MIN minutes, on
# PARTITION under ACCOUNT. Empty: every run one after the other in the command's process.
LAUNCHER  ?=
PARTITION ?=
ACCOUNT   ?=
GPUS_PER_JOB ?= 1
TIME_LIMIT_MIN ?= 240
LAUNCH_FLAGS = $(if $(LAUNCHER),--launcher $(LAUNCHER) --gpus-per-job $(GPUS_PER_JOB) --time-limit-min $(TIME_LIMIT_MIN) \
  $(if $(PARTITION),--partition $(PARTITION)) $(if $(ACCOUNT),--account $(ACCOUNT)))
# TENSORBOARD=DIR: train-all's runs also write TensorBoard curves, DIR/<variant>/ (`track` extra).
TENSORBOARD ?=
VIEW_MODE ?= multi-view

STAMP     := $(VENV)/.installed
RAW       := $(OUT)/raw.parquet
STORE     := $(STORE_DIR)/store.json
CLEAN     := $(OUT)/clean.parquet
SPLIT     := $(OUT)/split/train.parquet
TRAINALL  := $(OUT)/results/ablation.md
TEST_RAW  := $(OUT)/test.parquet
TEST_STORE := $(STORE_DIR)/.test_extracted
EXPERTS   := $(OUT)/experts/.complete
# The request of the training stages; rewritten only when it changes, so that a new SCALE
# reaches train-all/finetune (which then reuse, refuse or, with FORCE=1, redo each run).
REQUEST   := $(OUT)/.train_request
ENS       := $(OUT)/ensemble

.PHONY: help venv lint demo test data clean-data split train-all finetune ensemble package report all distclean rehearse-full .FORCE science science-selection science-selection-screen

help: ## list the targets
	@grep -E '^[a-zA-Z_-]+:.*## ' $(MAKEFILE_LIST) | awk -F':.*## ' '{printf "  %-12s %s\n", $$1, $$2}'

$(STAMP): pyproject.toml constraints.txt
	$(PYTHON) -m venv $(VENV)
	$(VENV)/bin/pip install -q --upgrade pip
	$(VENV)/bin/pip install -q -c constraints.txt -e '.[train,test,dev,science,cluster,track,postgres]'
	touch $@

venv: $(STAMP) ## create .venv: the kit with its train, test, dev, science, cluster, track and postgres extras, versions from constraints.txt

lint: $(STAMP) ## ruff: lint and formatting check of the whole tree (config in pyproject.toml)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

test: $(STAMP) ## run the test suite
	$(PY) -m pytest

# Only the default (synthetic) mirror is ever generated: a real MIRROR is never written to.
$(OUT)/mirror/train_manifest.jsonl $(OUT)/mirror/test_manifest.jsonl &: | $(STAMP)
	$(KIT) synth --out $(OUT)/mirror --seed $(SEED) --force

$(RAW): $(MANIFEST) | $(STAMP)
	$(KIT) ingest --root $(MIRROR) --manifest $(MANIFEST) --fps $(FPS) --meshes $(MESHES) --view-rule $(VIEW_RULE) --out $@

$(STORE): $(RAW)
	$(KIT) extract --manifest $(RAW) --out $(STORE_DIR) $(store_size_args) --format $(STORE_FORMAT) --workers $(WORKERS)

data: $(RAW) $(STORE) ## synth (default mirror only), ingest and extract

$(CLEAN): $(RAW) pipelines/clean.toml
	$(KIT) clean $(RAW) --out $@ --out-rejected $(OUT)/rejected.parquet --config pipelines/clean.toml --summary $(OUT)/clean_summary.json

clean-data: $(CLEAN) ## drop geometrically inconsistent annotations (clean.parquet, rejected.parquet)
	@if [ -f $(MIRROR)/synth_truth.json ]; then $(KIT) clean-score --rejected $(OUT)/rejected.parquet --truth $(MIRROR)/synth_truth.json --raw $(RAW); fi

$(SPLIT): $(CLEAN) pipelines/split.toml
	$(KIT) split $(CLEAN) --out $(OUT)/split --config pipelines/split.toml
	$(KIT) split-check $(OUT)/split/train.parquet $(OUT)/split/eval.parquet

split: $(SPLIT) ## clip-held-out split (split/train.parquet, split/eval.parquet, split/split_report.json)

$(REQUEST): .FORCE
	@mkdir -p $(OUT); echo "SCALE=$(SCALE)" > $@.new; if cmp -s $@.new $@; then rm $@.new; else mv $@.new $@; fi

$(TRAINALL): $(SPLIT) $(STORE) $(REQUEST) $(wildcard pipelines/train/*.toml pipelines/variants/*.toml)
	$(KIT) train-all --train $(OUT)/split/train.parquet --eval $(OUT)/split/eval.parquet --store $(STORE_DIR) --out $(OUT)/results --scale $(SCALE) $(if $(FORCE),--force) \
	  $(if $(WEIGHTS),--backbone-weights $(WEIGHTS)) $(if $(RESNET_WEIGHTS),--resnet-weights $(RESNET_WEIGHTS)) $(if $(ALLOW_RANDOM_INIT),--allow-random-init) \
	  $(if $(TENSORBOARD),--tensorboard $(TENSORBOARD)) $(LAUNCH_FLAGS)

train-all: $(TRAINALL) ## train the five ablation variants, predict, evaluate, write results/ablation.md

$(TEST_RAW): $(TEST_MANIFEST) | $(STAMP)
	$(KIT) ingest --root $(MIRROR) --manifest $(TEST_MANIFEST) --meshes $(MESHES) --view-rule $(VIEW_RULE) --out $@

$(TEST_STORE): $(TEST_RAW) $(STORE)
	$(KIT) extract --manifest $(TEST_RAW) --out $(STORE_DIR) $(store_size_args) --format $(STORE_FORMAT) --workers $(WORKERS)
	touch $@

$(EXPERTS): $(TRAINALL) $(REQUEST)
	for s in $(SYSTEM_A) $(SYSTEM_B); do \
	  $(KIT) finetune --base $(OUT)/results/runs/$$s/checkpoint.pt --all-objects --min-targets $(MIN_OBJECT_TARGETS) \
	    --train $(OUT)/split/train.parquet --store $(STORE_DIR) --out $(OUT)/experts/$$s --scale $(SCALE) $(if $(FORCE),--force) $(LAUNCH_FLAGS) || exit 1; \
	done
	touch $@

finetune: $(EXPERTS) ## object-specific fine-tuning of the two ensemble systems (experts/<system>/<alias>/)

$(ENS)/eval_%.npz: $(EXPERTS)
	$(KIT) predict --checkpoint $(OUT)/results/runs/$*/checkpoint.pt --experts $(OUT)/experts/$* --manifest $(OUT)/split/eval.parquet --store $(STORE_DIR) --out $@

$(ENS)/test_%.npz: $(EXPERTS) $(TEST_STORE)
	$(KIT) predict --checkpoint $(OUT)/results/runs/$*/checkpoint.pt --experts $(OUT)/experts/$* --manifest $(TEST_RAW) --store $(STORE_DIR) --out $@

$(ENS)/eval_ensemble.npz: $(ENS)/eval_$(SYSTEM_A).npz $(ENS)/eval_$(SYSTEM_B).npz
	$(KIT) ensemble $^ --input-weights 0.5,0.5 --out $@
	$(KIT) evaluate $@ --labels $(OUT)/split/eval.parquet --json $(ENS)/eval_ensemble_metrics.json

$(ENS)/test_ensemble.npz: $(ENS)/test_$(SYSTEM_A).npz $(ENS)/test_$(SYSTEM_B).npz
	$(KIT) ensemble $^ --input-weights 0.5,0.5 --out $@

ensemble: $(ENS)/eval_ensemble.npz $(ENS)/test_ensemble.npz ## 50/50 ensemble of the two expert systems (scored on eval)

$(SUBMISSION): $(ENS)/test_ensemble.npz $(TEST_MANIFEST)
	$(KIT) package $< --manifest $(TEST_MANIFEST) --out $@ --view-mode $(VIEW_MODE) --no-external-data --force
	$(KIT) validate $@ --manifest $(TEST_MANIFEST)

package: $(SUBMISSION) ## the official submission zip (predictions.jsonl at its root) + report, validated

$(OUT)/report/index.html: $(TRAINALL) $(SPLIT) $(STORE)
	$(KIT) report --results $(OUT)/results --eval $(OUT)/split/eval.parquet --store $(STORE_DIR) --out $(OUT)/report --frames 4 \
	  $(if $(wildcard $(ENS)/eval_ensemble.npz),--pred expert_ensemble=$(ENS)/eval_ensemble.npz)

report: $(OUT)/report/index.html ## HTML report: ablation table, error plots, overlays (report/index.html)

all: data clean-data split train-all finetune ensemble package report ## the whole loop: data -> ... -> package -> report

demo: $(STAMP) ## set up and run the whole loop on the synthetic default, then print a summary
	$(MAKE) all
	$(PY) -m show3d_kit.summary --out $(OUT) --submission $(SUBMISSION)

# The full-scale path on a small 1024x1280 mirror, on this CPU (long; not part of the tests).
REHEARSE_RUN ?= $(OUT)/rehearse
REHEARSE_GLOBAL_BATCH ?= 1
rehearse-full: $(STAMP) ## rehearse the full-scale path end to end on this CPU (real architectures)
	$(KIT) rehearse --run $(REHEARSE_RUN) --global-batch $(REHEARSE_GLOBAL_BATCH)

# --- make science: the ablation on a frozen pretrained encoder (docs/science.md) ---------------
SCI       := $(OUT)/science
SCI_MIRROR := $(SCI)/mirror
SCI_FPS   ?= 60
SCI_MAX_SIDE ?= 200
SCI_ENCODER ?= pipelines/variants/dino_direct.science.toml

$(SCI_MIRROR)/train_manifest.jsonl: pipelines/science/synth.toml | $(STAMP)
	$(KIT) synth --out $(SCI_MIRROR) --config pipelines/science/synth.toml --seed $(SEED) --force --workers $(WORKERS)

$(SCI)/raw.parquet: $(SCI_MIRROR)/train_manifest.jsonl
	$(KIT) ingest --root $(SCI_MIRROR) --manifest $< --fps $(SCI_FPS) --meshes $(SCI_MIRROR)/objects --view-rule $(VIEW_RULE) --out $@

$(SCI)/clean.parquet: $(SCI)/raw.parquet pipelines/clean.toml
	$(KIT) clean $< --out $@ --out-rejected $(SCI)/rejected.parquet --config pipelines/clean.toml --summary $(SCI)/clean_summary.json

$(SCI)/split/train.parquet: $(SCI)/clean.parquet pipelines/science/split.toml
	$(KIT) split $< --out $(SCI)/split --config pipelines/science/split.toml
	$(KIT) split-check $(SCI)/split/train.parquet $(SCI)/split/eval.parquet

# Train side at 10 fps (every 6th frame: its windows f + 6k stay on such frames), eval at 60 fps;
# the store (and the feature store) hold only the frames these need.
$(SCI)/split/train_10fps.parquet: $(SCI)/split/train.parquet
	$(KIT) subsample $< --every 6 --out $@

$(SCI)/store/store.json: $(SCI)/split/train_10fps.parquet
	$(KIT) extract --manifest $< --out $(SCI)/store --max-side $(SCI_MAX_SIDE) --workers $(WORKERS)
	$(KIT) extract --manifest $(SCI)/split/eval.parquet --out $(SCI)/store --max-side $(SCI_MAX_SIDE) --workers $(WORKERS)

$(SCI)/features/features.json: $(SCI)/store/store.json $(SCI_ENCODER)
	$(KIT) features --store $(SCI)/store --model-config $(SCI_ENCODER) --out $(SCI)/features --force

$(SCI)/ablation.md: $(SCI)/split/train_10fps.parquet $(SCI)/features/features.json pipelines/science/science.toml
	$(KIT) science --config pipelines/science/science.toml --train $(SCI)/split/train_10fps.parquet --eval $(SCI)/split/eval.parquet \
	  --store $(SCI)/store --features $(SCI)/features --out $(SCI) --workers 1 $(LAUNCH_FLAGS)

science: ## the ablation in the science regime: frozen pretrained encoder, 3 seeds, step-wise CIs (science/ablation.md)
	@start=$$(date +%s); $(MAKE) --no-print-directory $(SCI)/ablation.md && echo "make science: $$(( $$(date +%s) - start )) s"

# --- make science-selection: the surface selection's settings (issue 23, docs/science.md) ----
# Screening: every setting, one seed, trained on the validation carve-out's train side and
# scored on its validation clips (pipelines/science/validation.toml); then the settings it
# picks, three seeds on the eval split, sharing make science's runs (same OUT, own table).
SCI_VAL := $(SCI)/split/validation

$(SCI_VAL)/train.parquet: $(SCI)/split/train_10fps.parquet pipelines/science/validation.toml
	$(KIT) split $< --out $(SCI_VAL) --config pipelines/science/validation.toml
	$(KIT) split-check $(SCI_VAL)/train.parquet $(SCI_VAL)/eval.parquet

$(SCI)/selection_screen/selection_screen.md: $(SCI_VAL)/train.parquet $(SCI)/features/features.json pipelines/science/selection_screen.toml
	$(KIT) science --config pipelines/science/selection_screen.toml --train $(SCI_VAL)/train.parquet --eval $(SCI_VAL)/eval.parquet \
	  --store $(SCI)/store --features $(SCI)/features --out $(SCI)/selection_screen --workers 1 $(LAUNCH_FLAGS)

$(SCI)/selection.md: $(SCI)/selection_screen/selection_screen.md pipelines/science/selection.toml
	$(KIT) science --config pipelines/science/selection.toml --train $(SCI)/split/train_10fps.parquet --eval $(SCI)/split/eval.parquet \
	  --store $(SCI)/store --features $(SCI)/features --out $(SCI) --workers 1 $(LAUNCH_FLAGS)

science-selection-screen: ## the selection's settings, one seed each, on the validation carve-out (science/selection_screen/)
	@start=$$(date +%s); $(MAKE) --no-print-directory $(SCI)/selection_screen/selection_screen.md && echo "make science-selection-screen: $$(( $$(date +%s) - start )) s"

science-selection: ## the screened settings, 3 seeds on the eval split, with per-row JSSR diagnostics (science/selection.md)
	@start=$$(date +%s); $(MAKE) --no-print-directory $(SCI)/selection.md && echo "make science-selection: $$(( $$(date +%s) - start )) s"

distclean: ## remove the default work folder
	rm -rf $(OUT)
