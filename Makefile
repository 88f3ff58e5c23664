# Two commands on a fresh machine: `make run` and `make test`.
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: run test lint model model-check model-epipolar model-miscalibrated peers bench clean interfaces

$(PY):
	python3.11 -m venv $(VENV) || python3 -m venv $(VENV)

$(STAMP): pyproject.toml | $(PY)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test,interfaces,ray,train]'
	$(MAKE) interfaces
	$(PY) -m annvs.warm
	touch $(STAMP)

# Interface packages PyPI has no wheel for (tf2_msgs), built with the rosidl wheels into .venv
# (cmake, g++ and make from the OS; ~10 s on 2 cores).
interfaces: | $(PY)
	@for pkg in $(notdir $(wildcard interfaces/*)); do \
	  mkdir -p build/$$pkg && cd build/$$pkg && \
	  cmake $(CURDIR)/interfaces/$$pkg -DCMAKE_INSTALL_PREFIX=$(CURDIR)/$(VENV) \
	    -DCMAKE_PREFIX_PATH=$(CURDIR)/$(VENV) -DPython3_EXECUTABLE=$(CURDIR)/$(PY) \
	    -DBUILD_TESTING=OFF > cmake.log && $(MAKE) -j2 > make.log && $(MAKE) install > install.log \
	  || { echo "interfaces: building $$pkg failed, see build/$$pkg/*.log"; exit 1; }; \
	  cd $(CURDIR); \
	done

# Without ARGS: the three laws (Jacobian, shipped ANN, epipolar) on the default scenario, side by side.
run: $(STAMP)
	$(PY) run_all.py $(or $(ARGS),--compare)

test: $(STAMP)
	$(PY) -m ruff check src tests bench launch run_all.py
	$(PY) -m pytest -q $(PYTEST_ARGS)

# The arm of `make model` and `make model-check`: puma560 (models/), or another of
# scenarios.ROBOT_NAMES (models/ROBOT/: ur5 and panda are shipped); and the target: box, or
# another of targets.TARGET_NAMES (models/[ROBOT/]TARGET/: the PUMA's apriltag is shipped).
ROBOT ?= puma560
TARGET ?= box
MODEL_DIR = models/$(if $(filter puma560,$(ROBOT)),,$(ROBOT)/)$(if $(filter box,$(TARGET)),,$(TARGET)/)

# Regenerates the shipped ANN model of ROBOT from scratch (workspace patterns, synthetic states,
# the factored fits, two DAgger rounds; 26–30 min on 2 cores, deterministic: make model-check).
model: $(STAMP)
	$(VENV)/bin/annvs-train --regenerate $(MODEL_DIR) --robot $(ROBOT) --target $(TARGET) --workers 2

# Regenerates ROBOT's model into runs/model-check and compares it with the shipped one, byte
# for byte (the card differs: its code_version, date and timings).
model-check: $(STAMP)
	rm -rf runs/model-check
	$(VENV)/bin/annvs-train --regenerate runs/model-check/ --robot $(ROBOT) --target $(TARGET) --workers 2
	cmp $(MODEL_DIR)ann.safetensors runs/model-check/ann.safetensors && \
	  echo "model-check: identical, sha256 $$(sha256sum < $(MODEL_DIR)ann.safetensors | cut -c1-64)"

# An ANN taught by the epipolar law (issue 23; not shipped, see README "The epipolar law").
model-epipolar: $(STAMP)
	$(VENV)/bin/annvs-train --regenerate models/epipolar/ --teacher epipolar --structure gain --workers 2

# An ANN taught with the miscalibrated family's true camera and mount (issue 24's report; not
# shipped, see docs/benchmarks.md "Miscalibrated camera").
model-miscalibrated: $(STAMP)
	$(VENV)/bin/annvs-train --regenerate models/miscalibrated/ --family miscalibrated --true-camera --workers 2

# The control step vs ViSP 3.5 (C++): builds shared/peers/visp into build/visp-peer; needs
# `apt-get install -y libvisp-dev g++ pkg-config` (bench/peers.py says so when they are missing).
peers: $(STAMP)
	$(PY) bench/peers.py --json out/peers.json

# The ROS-free speed benches, JSON in out/, then their tables copied into README.md.
bench: $(STAMP)
	$(PY) bench/peers.py --json out/peers.json
	$(PY) bench/control_step.py --json out/control_step.json
	$(PY) bench/sim_rtf.py --no-node --json out/sim_rtf.json
	$(PY) bench/patterns.py --episodes 100 --baseline 7679d9f --json out/patterns.json
	$(PY) bench/readme.py out/peers.json out/control_step.json out/sim_rtf.json out/patterns.json

lint: $(STAMP)
	$(PY) -m ruff check src tests bench launch run_all.py

clean:
	rm -rf $(VENV) build *.egg-info src/*.egg-info
