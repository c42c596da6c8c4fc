# vkpipe — two commands: `make demo` renders an example, `make test` runs the tests.
# Each installs what it needs (Debian packages, the .venv) and is a no-op the second time.

PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMPS := .stamps
APT_PACKAGES := mesa-vulkan-drivers libvulkan1 glslang-tools vulkan-validationlayers
GLSLANG ?= glslangValidator
SHADER_INCLUDES := $(wildcard shaders_glsl/*.glsl shaders_glsl/shapes/*.glsl)
# $(call apt_ensure,PACKAGES,WHO): install the missing Debian packages with apt-get
# as root; otherwise print the one apt command to run and fail.
define apt_ensure
missing=$$(for p in $(1); do dpkg-query -W -f='$${Status}\n' $$p 2>/dev/null | grep -q "install ok installed" || echo $$p; done); \
if [ -n "$$missing" ]; then \
  if [ "$$(id -u)" = 0 ]; then \
    echo "installing Debian packages for $(2): $$missing"; \
    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $$missing >/dev/null || exit 1; \
  else \
    echo "$(2) needs Debian packages: sudo apt-get install $$missing"; exit 1; \
  fi; \
fi
endef
DEMO_SCENE ?= examples/sphere.toml
DEMO_OUT ?= out/sphere.png

.PHONY: demo test spirv system venv bytecode clean examples goldens

demo: bytecode
	@mkdir -p out
	$(VENV)/bin/vkpipe render $(DEMO_SCENE) -o $(DEMO_OUT)
	@echo "wrote $(abspath $(DEMO_OUT))"

test: bytecode
	VKPIPE_VALIDATION=1 $(PY) -m pytest -q

system: $(STAMPS)/system
$(STAMPS)/system:
	@mkdir -p $(STAMPS)
	@$(call apt_ensure,$(APT_PACKAGES),vkpipe)
	@touch $@

venv: $(STAMPS)/venv
$(STAMPS)/venv: $(STAMPS)/system pyproject.toml
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	@# "compat" editable mode puts the checkout on sys.path with a .pth line; the default
	@# import-hook finder adds to every start (docs/performance.md).
	@# .[test] brings the tools extra (charts, FLIP) and a setuptools that builds wheels without
	@# build isolation (tests/test_wheel.py).
	$(PY) -m pip install -q -e '.[test]' --config-settings editable_mode=compat 2>/dev/null \
	  || $(PY) -m pip install -q -e '.[test]'
	@touch $@

# Build a wheel from the files git would commit, install it into a new venv that cannot see
# the checkout, and render every example with it, byte for byte as here (part of `make test`).
.PHONY: wheel-check
wheel-check: bytecode
	VKPIPE_VALIDATION=1 $(PY) -m pytest -q tests/test_wheel.py

# With PYTHONDONTWRITEBYTECODE set (as on these machines) Python never caches bytecode
# itself, so every start would recompile each edited module (a cold-start cost,
# docs/performance.md). compileall rewrites only the stale .pyc files.
bytecode: venv
	@$(PY) -m compileall -q vkpipe

# Recompile the stale SPIR-V (needs glslangValidator); the .spv files are committed. What is
# built from what, and with which flags (each shading model's stages, their -DTEXTURED
# variants in spirv/textured/, the composite pass, the compute kernels), is
# `python -m vkpipe.shaders`: SOURCE OUTPUT FLAGS... a line. A target is stale when its
# source or any include is newer than it.
spirv: venv
	@targets=$$($(PY) -m vkpipe.shaders) || exit 1; \
	echo "$$targets" | while read -r source output flags; do \
	  if [ ! -f "$$output" ] || [ -n "$$(find $$source $(SHADER_INCLUDES) -newer $$output)" ]; then \
	    mkdir -p "$$(dirname $$output)"; \
	    echo "$(GLSLANG) $$flags -o $$output $$source"; \
	    $(GLSLANG) $$flags -o $$output $$source || exit 1; \
	  fi; \
	done

# Re-render the README pictures from the example scenes.
examples: venv
	@mkdir -p docs/images
	@for scene in examples/*.toml; do \
	  name=$$(basename $$scene .toml); \
	  $(VENV)/bin/vkpipe render $$scene -o docs/images/$$name.png --width 320 --height 240 || exit 1; \
	  echo "docs/images/$$name.png"; \
	done

# Rewrite the goldens of tests/test_goldens.py that are missing or fail (look at them before committing).
goldens: venv
	VKPIPE_VALIDATION=1 $(PY) -m pytest -q tests/test_goldens.py --vkpipe-update-goldens

clean:
	rm -rf $(STAMPS) out

# Benchmarks: vkpipe (its default path, and path = forward / deferred) against moderngl (EGL,
# GL llvmpipe; with uniforms, and with the material as GLSL constants, one-sided, d24) and wgpu-py
# (lavapipe), interleaved in one run; writes benchmarks/results/latest.{json,md}. BENCH_ARGS=--quick for a smoke run;
# BENCH_ARGS="--baseline REV" also runs vkpipe as of git revision REV, for before/after ratios.
BENCH_APT_PACKAGES := libegl1 libegl-mesa0 libgl1 libgl1-mesa-dri libopengl0
BENCH_ARGS ?=
.PHONY: bench bench-deps bench-steady bench-profile bench-formula bench-mesh bench-paths

bench: bench-deps
	$(PY) benchmarks/run.py --check --readme $(BENCH_ARGS)

# Each steady-state optimization switched off in turn beside the default (benchmarks/steady.py).
bench-steady: bytecode
	$(PY) benchmarks/steady.py

# Forward against deferred phong on the accuracy chart (benchmarks/path_accuracy.py): the sphere,
# torus and flag examples, every fixed and 2-D grid point by both paths; the triangles each needs to
# reach 0.5/255 mean error. Writes benchmarks/results/path_accuracy/ and docs/images/accuracy/paths_*.png.
# About 2-3 minutes on 2 cores; PATHS_ARGS=--quick for a smoke run.
PATHS_ARGS ?=
bench-paths: bytecode
	$(PY) benchmarks/path_accuracy.py $(PATHS_ARGS)

# Host phases and device stages of W1-W3 frames, and the phases of a cold start (benchmarks/breakdown.py).
bench-profile: bytecode
	$(PY) benchmarks/breakdown.py

# W3 with the flag written as a formula, by each evaluation path (benchmarks/results/formula.{md,json}).
bench-formula: bytecode
	$(PY) benchmarks/formula_animation.py

# A 1,000,000-triangle PLY: first frame and steady frame against the built-in torus
# (benchmarks/results/mesh.*), and the exact reference on a 100k-triangle mesh (mesh_reference.*).
bench-mesh: bytecode
	$(PY) benchmarks/mesh_scale.py
	$(PY) benchmarks/mesh_reference_speed.py

# Batches on Dask (benchmarks/batch_scaling.py): W3's animated flag for 240 frames and a 64-scene
# sweep of W1, serially and on 1, 2, 4 workers of a LocalCluster and of a localhost cluster of
# dask scheduler + dask worker processes; frames/s, efficiency, per-task overhead, best chunk size
# (benchmarks/results/batch.{md,csv,json}). About 10 minutes on 2 cores. BATCH_ARGS=--quick: a smoke run.
BATCH_ARGS ?=
.PHONY: bench-batch

bench-batch: bytecode
	$(PY) benchmarks/batch_scaling.py $(BATCH_ARGS)

bench-deps: bytecode
	@$(call apt_ensure,$(BENCH_APT_PACKAGES),the moderngl peer (EGL))
	@# The same "compat" editable mode as the venv: the default finder would slow every start.
	$(PY) -m pip install -q -e '.[test,bench]' --config-settings editable_mode=compat 2>/dev/null \
	  || $(PY) -m pip install -q -e '.[test,bench]'

# Accuracy against speed (docs/accuracy.md): sweep tessellation, shading and MSAA for the
# examples and the 64-sphere scene; writes benchmarks/results/accuracy/{NAME.csv,NAME.png,summary.md}
# and moves the three charts the docs show to docs/images/accuracy/ (their one committed copy).
# ACCURACY_ARGS=--quick for a smoke run.
ACCURACY_SCENES := $(wildcard examples/*.toml) benchmarks/accuracy/spheres64_depths.toml
ACCURACY_ARGS ?=
.PHONY: bench-accuracy

bench-accuracy: venv
	$(VENV)/bin/vkpipe bench $(ACCURACY_SCENES) -o benchmarks/results/accuracy --versus 256,128 $(ACCURACY_ARGS)
	@mkdir -p docs/images/accuracy
	mv benchmarks/results/accuracy/sphere.png benchmarks/results/accuracy/flag.png \
	  benchmarks/results/accuracy/spheres64_depths.png docs/images/accuracy/

# Reliability figures (docs/reliability.md): memory and time of extreme inputs, each in a fresh
# process with a timeout; writes benchmarks/results/reliability.{json,md}. RELIABILITY_ARGS=--quick
# for a smoke run. MP4 rows need the video extra (pip install -e '.[video]').
RELIABILITY_ARGS ?=
.PHONY: bench-reliability

bench-reliability: bytecode
	$(PY) benchmarks/reliability.py $(RELIABILITY_ARGS)

# Fuzz campaign (tests/fuzz/campaign.py): FUZZ_CASES generated command lines through the real CLI,
# validation layer on; writes benchmarks/results/fuzz.{md,json} and fails if any case broke the rule
# (exit 0 with an empty stderr and a valid PNG, or exit 2/3 with one line on stderr).
FUZZ_CASES ?= 10000
FUZZ_SEED ?= 0
.PHONY: fuzz

fuzz: bytecode
	$(PY) tests/fuzz/campaign.py --cases $(FUZZ_CASES) --seed $(FUZZ_SEED)
