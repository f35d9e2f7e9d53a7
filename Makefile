# cpgjax developer entry points. `make setup` is idempotent and is the only install path.
# A plain `make setup` (and `make demo`) installs what a CPU machine runs; `make test` adds the
# `warp` extra (MuJoCo Warp and warp-lang, about 400 MB), the `cluster` extra (Ray, about
# 250 MB) and the `rl` extra (brax, for `cpgjax rl`) so the suite tests those paths too:
# `make setup EXTRAS=dev,warp,cluster,rl` does the same by hand.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
EXTRAS ?= dev
comma := ,
STAMP = $(VENV)/.installed-$(subst $(comma),-,$(EXTRAS))

.PHONY: setup upgrade test test-fast lint demo paper bench clean

$(BIN)/python:
	$(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip

# pip prints its own progress (what it collects, a bar while it installs): the install takes
# a minute or more. setuptools' information-only note on editable installs ("Editable
# installation... folders with the same name as your package") is left out; its real
# warnings are not.
# MuJoCo 4 splits the package: `mujoco` is a thin wrapper over `mujoco-core`, which writes the
# same files a 3.x `mujoco` owns, so pip's upgrade (install 4.x, then remove 3.x) deletes
# mujoco-core's bindings and `import mujoco` fails. A venv that holds a 3.x MuJoCo therefore
# drops it (and its MJX and MuJoCo Warp) before the install.
$(STAMP): pyproject.toml | $(BIN)/python
	@if $(BIN)/python -c "import importlib.metadata as m, sys; \
	  sys.exit(0 if int(m.version('mujoco').split('.')[0]) < 4 else 1)" 2>/dev/null; then \
	  echo "upgrading MuJoCo 3.x to 4.x: removing the old mujoco, mujoco-mjx and mujoco-warp first"; \
	  $(BIN)/python -m pip uninstall -q -y mujoco mujoco-mjx mujoco-warp warp-lang; fi
	PYTHONWARNINGS='ignore:Editable installation' $(BIN)/python -m pip install -e '.[$(EXTRAS)]'
	@# Offscreen rendering (video, snapshots) on a headless CPU machine uses OSMesa.
	-@if ! ldconfig -p 2>/dev/null | grep -q libOSMesa; then \
	  if command -v apt-get >/dev/null && [ "$$(id -u)" = 0 ]; then \
	    (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq libosmesa6 >/dev/null) \
	      || echo "note: could not install libosmesa6; videos and snapshots will be skipped"; \
	  else echo "note: libOSMesa not found; install libosmesa6 for videos and snapshots"; fi; fi
	touch $@

setup: $(STAMP)

# Re-install into an existing venv (e.g. one made for an older pin), whatever its stamps say.
upgrade:
	rm -f $(VENV)/.installed-*
	@$(MAKE) --no-print-directory setup EXTRAS=$(EXTRAS)

test:
	@$(MAKE) --no-print-directory setup EXTRAS=dev,warp,cluster,rl
	$(BIN)/python -m pytest -q -n 2 --dist loadfile --durations=25 --max-worker-restart=2

test-fast:
	@$(MAKE) --no-print-directory setup EXTRAS=dev,warp
	$(BIN)/python -m pytest -q -m "not slow"

lint: setup
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

demo: setup
	$(BIN)/cpgjax demo

paper: setup
	$(BIN)/cpgjax paper --out runs/paper

bench: setup
	$(BIN)/cpgjax bench

clean:
	rm -rf $(VENV) .pytest_cache build *.egg-info
