# dualstage: `make run` starts the application, `make test` runs the whole suite. Both set up .venv first.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
# Debian packages the GUI and OpenGL tests need: an X server with GLX, the xcb libraries Qt's xcb platform
# loads, EGL/Mesa for headless OpenGL, and fonts so that screenshots have text.
SYSTEM_PACKAGES := xvfb xauth x11-utils libgl1 libegl1 libgl1-mesa-dri libglx-mesa0 libegl-mesa0 \
	libxkbcommon-x11-0 libxcb-cursor0 libxcb-icccm4 libxcb-image0 libxcb-keysyms1 libxcb-randr0 \
	libxcb-render-util0 libxcb-shape0 libxcb-xinerama0 libxcb-xkb1 libdbus-1-3 libfontconfig1 fonts-dejavu-core
XVFB_RUN := xvfb-run -a -s "-screen 0 1600x1000x24 +extension GLX +render -noreset"

.PHONY: install system-packages run test lint typecheck layers pytest bench clean

# setuptools says of every editable install through a package-dir mapping (ours: app/ -> dualstage.app)
# that "folders in your working directory with the same name as your package" may shadow it: none has the
# name dualstage here, so that one notice is silenced; any other warning still shows.
$(STAMP): pyproject.toml constraints.txt
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	PYTHONWARNINGS="ignore:Editable installation" $(BIN)/python -m pip install --quiet -c constraints.txt -e ".[test,basler]"
	touch $(STAMP)

install: $(STAMP)

# Installs the missing system packages when run as root on Debian/Ubuntu; elsewhere it says what is missing.
system-packages:
	@missing=""; for p in $(SYSTEM_PACKAGES); do \
		dpkg-query -W -f='$${Status}' $$p 2>/dev/null | grep -q "ok installed" || missing="$$missing $$p"; \
	done; \
	if [ -z "$$missing" ]; then exit 0; fi; \
	if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null; then \
		echo "installing system packages:$$missing"; \
		(apt-get install -y -qq --no-install-recommends $$missing >/dev/null 2>&1 || \
		 (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends $$missing)); \
	else \
		echo "missing system packages (install them as root):$$missing" >&2; \
	fi

run: install
	@if [ -z "$$DISPLAY$$WAYLAND_DISPLAY" ]; then \
		echo "No display: running the headless demo instead (images in demo-output/)."; \
		$(BIN)/dualstage demo --out demo-output; \
	elif ! $(BIN)/dualstage gui --check >/dev/null 2>&1; then \
		echo "The desktop application cannot start here (dualstage gui --check says why); running the headless demo."; \
		$(BIN)/dualstage demo --out demo-output; \
	else \
		$(BIN)/dualstage gui; \
	fi

lint: install
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

typecheck: install
	@mkdir -p build/typecheck/dualstage
	@for d in app instrument processing plugins resources; do ln -sfn ../../../$$d build/typecheck/dualstage/$$d; done
	$(BIN)/mypy

layers: install
	$(BIN)/lint-imports

pytest: install system-packages
	$(XVFB_RUN) env QT_QPA_PLATFORM=xcb $(BIN)/python -m pytest -q

test: lint typecheck layers pytest

clean:
	rm -rf $(VENV) build *.egg-info demo-output
