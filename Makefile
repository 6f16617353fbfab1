# Everything the project needs is set up from the lock file on first use:
#   make demo   the main job on the default (synthetic) corpus
#   make test   the test suite
# Both create .venv from uv.lock (uv itself goes into .tools/ from PyPI), install the Debian
# packages offscreen rendering needs (apt-get, only when missing), and fetch the MediaPipe hand
# model from its PyPI wheel with checksums (scripts/fetch_hand_model.py).

PYTHON ?= python3.11
UV_VERSION := 0.13.8
UV := .tools/bin/uv
VENV := .venv
BIN := $(VENV)/bin
SYNCED := $(VENV)/.synced-$(shell cat uv.lock pyproject.toml 2>/dev/null | sha1sum | cut -c1-12)
MODEL := .cache/models/hand_landmarker.task
ROBOT_MODELS := .cache/models/robosuite/MANIFEST.sha256
# libosmesa6 libgl1 libegl1: MuJoCo offscreen rendering. The FFmpeg 5.1 shared libraries (Debian 12):
# torchcodec 0.10, lerobot's default video decoder, links against them and finds none on a bare machine
APT_PACKAGES := libosmesa6 libgl1 libegl1 libavutil57 libavcodec59 libavformat59 libavdevice59 libavfilter8 \
	libswscale6 libswresample4
OUT ?= out/demo
export MUJOCO_GL ?= osmesa
export PYOPENGL_PLATFORM ?= $(MUJOCO_GL)

.PHONY: env sysdeps models demo test test-fast bench lint clean

$(UV):
	$(PYTHON) -m venv .tools
	.tools/bin/pip install --quiet uv==$(UV_VERSION)

$(SYNCED): $(UV) uv.lock pyproject.toml
	$(UV) sync --frozen --compile-bytecode --python $(PYTHON)
	rm -f $(VENV)/.synced-* && touch $@

env: $(SYNCED) sysdeps models

sysdeps:
	@missing=""; for p in $(APT_PACKAGES); do dpkg -s $$p >/dev/null 2>&1 || missing="$$missing $$p"; done; \
	if [ -n "$$missing" ]; then echo "apt-get install:$$missing"; \
	  apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $$missing; fi

models: $(MODEL) $(ROBOT_MODELS)

$(MODEL): scripts/fetch_hand_model.py | $(UV)
	.tools/bin/python scripts/fetch_hand_model.py --dest $@

# Panda gripper + arm MJCF and meshes from the robosuite 1.5.2 wheel (MIT), checked file by file;
# the touch keeps make from re-checking when only the script changed and the install is current
$(ROBOT_MODELS): scripts/fetch_robot_models.py | $(UV)
	.tools/bin/python scripts/fetch_robot_models.py --dest $(dir $@)
	@touch $@

# exit 1 from howtransfer means "some demo failed" (listed in the summary); that is a result, not
# a broken job: make fails only on usage/config errors (2) or a crash
demo: env
	$(BIN)/howtransfer demo --out $(OUT) || [ $$? -eq 1 ]

test: env
	$(BIN)/python -m pytest -q

test-fast: env
	$(BIN)/python -m pytest -q -m "not slow"

bench: env
	for b in bench/*_bench.py; do echo "== $$b"; $(BIN)/python $$b || exit 1; done

lint: $(SYNCED)
	$(BIN)/ruff check howtransfer schemas storage tasks flows tests bench scripts

clean:
	rm -rf out .pytest_cache .ruff_cache
