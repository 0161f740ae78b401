# piezo_ros: `make demo` and `make test` set themselves up (they create .venv through `make venv`).
PYTHON ?= python3
VENV := $(CURDIR)/.venv
BIN := $(VENV)/bin
DEPS_STAMP := $(VENV)/.deps-installed
PKG_STAMP := $(VENV)/.pkg-installed
SOURCES := $(shell find piezo_ros config launch resource -type f -not -name '*.pyc') setup.py setup.cfg package.xml
export AMENT_PREFIX_PATH := $(VENV)
export ROS_AUTOMATIC_DISCOVERY_RANGE := LOCALHOST
PYTEST_ARGS ?=
QUICK ?=
OUT ?= runs/demo
AMPLITUDES := 80 90 100

.PHONY: venv test demo bench clean

venv: $(PKG_STAMP)

$(DEPS_STAMP): requirements-ros.txt setup.py
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -r requirements-ros.txt
	$(BIN)/pip install --quiet '.[test]'
	@# Foxglove's own schema parser for test_bag, where npm is (the test says when it is absent)
	-command -v npm >/dev/null && npm install --silent --no-audit --no-fund \
		--prefix $(VENV)/node @foxglove/rosmsg@5.0.5
	touch $@

# a regular (not editable) install, so the ament index marker and config/ land in .venv/share
$(PKG_STAMP): $(DEPS_STAMP) $(SOURCES)
	$(BIN)/pip install --quiet --no-deps --force-reinstall .
	rm -rf build *.egg-info
	@# where `ros2 run` and `ros2 launch` look: <prefix>/lib/<package>/<executable>
	mkdir -p $(VENV)/lib/piezo_ros
	for exe in $$($(BIN)/python -c "from importlib.metadata import entry_points; \
		print(*(e.name for e in entry_points(group='console_scripts') \
		if e.value.startswith('piezo_ros.')))"); do \
		ln -sf ../../bin/$$exe $(VENV)/lib/piezo_ros/$$exe; done
	@# one line for a shell: `source .venv/setup.bash` (the venv, and the venv as an ament prefix)
	printf '%s\n' '. "$(VENV)/bin/activate"' \
		'export AMENT_PREFIX_PATH="$(VENV)$${AMENT_PREFIX_PATH:+:$$AMENT_PREFIX_PATH}"' \
		'export ROS_AUTOMATIC_DISCOVERY_RANGE=$${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}' \
		> $(VENV)/setup.bash
	touch $@

test: venv
	$(BIN)/python -m pytest $(PYTEST_ARGS)

# the paper's experiments through the real nodes as processes, then figures and a results table
demo: venv
	@if [ -e "$(OUT)" ]; then echo "make demo: $(OUT) exists already, not overwriting; remove it or use make demo OUT=another/dir"; exit 1; fi
	@export ROS_DOMAIN_ID=$${ROS_DOMAIN_ID:-$$((100 + $$$$ % 100))}; \
	for a in $(AMPLITUDES); do \
		$(BIN)/piezo_experiment --amplitude $$a --frequency-hz 1 --cycles 5 --rate-hz 1000 \
			--out $(OUT)/triangle_$${a}V_1Hz || exit 1; \
	done
	$(BIN)/piezo_report $(foreach a,$(AMPLITUDES),$(OUT)/triangle_$(a)V_1Hz) --out $(OUT)
	@export ROS_DOMAIN_ID=$${ROS_DOMAIN_ID:-$$((100 + $$$$ % 100))}; \
	$(BIN)/piezo_experiment --amplitude 100 --cycles 2 --joint-names x y z \
		--alpha 0.30 0.38 0.46 --out $(OUT)/xyz_100V_1Hz
	$(BIN)/piezo_report $(OUT)/xyz_100V_1Hz --out $(OUT)/xyz
	@export ROS_DOMAIN_ID=$${ROS_DOMAIN_ID:-$$((100 + $$$$ % 100))}; \
	$(BIN)/python -m piezo_ros.cli.closed_loop --through-nodes --out $(OUT)/closed_loop
	$(BIN)/piezo_identify $(OUT)/triangle_80V_1Hz $(OUT)/triangle_100V_1Hz \
		--holdout $(OUT)/triangle_90V_1Hz --out $(OUT)/identified_triangles.yaml
	@export ROS_DOMAIN_ID=$${ROS_DOMAIN_ID:-$$((100 + $$$$ % 100))}; \
	$(BIN)/piezo_experiment --waveform-params config/identify_steps.yaml --out $(OUT)/steps
	$(BIN)/piezo_identify $(OUT)/steps --out $(OUT)/identified_steps.yaml
	$(BIN)/piezo_identify test/data/real_stage_train.csv --out $(OUT)/identified_real_stage.yaml
	$(BIN)/piezo_identify test/data/real_stage_train.csv --model bouc_wen \
		--out $(OUT)/identified_real_stage_bouc_wen.yaml
	$(BIN)/python -m piezo_ros.cli.closed_loop --out $(OUT)/real_stage_twin_tracking --twin \
		$(OUT)/identified_real_stage.yaml $(OUT)/identified_real_stage_bouc_wen.yaml
	$(BIN)/piezo_simulate $(OUT)/identified_real_stage.yaml test/data/real_stage_train.csv \
		--out $(OUT)/predicted_real_stage.csv
	@export ROS_DOMAIN_ID=$${ROS_DOMAIN_ID:-$$((100 + $$$$ % 100))}; \
	$(BIN)/piezo_experiment --params-file $(OUT)/identified_real_stage.yaml \
		--waveform-params config/real_stage_sine.yaml --out $(OUT)/real_stage_twin
	$(BIN)/piezo_report $(OUT)/real_stage_twin --out $(OUT)/real_stage_twin_report
	@echo "make demo: bags, figures (PNG), results.md and results.csv, identified_*.yaml/.md are in $(OUT)"

# benchmarks, not tests: tables printed and written under runs/bench (about 10 minutes;
# QUICK=1: every row once with short windows, about 3 minutes)
bench: venv
	@export ROS_DOMAIN_ID=$${ROS_DOMAIN_ID:-$$((100 + $$$$ % 100))}; QUICK=$(QUICK) $(BIN)/python -m benchmarks.run

clean:
	rm -rf $(VENV) build install log *.egg-info .pytest_cache
