# Two commands for a fresh machine:
#   make demo   set up .venv, plan and fly a full mission in the simulator, draw its pictures
#   make test   set up .venv and run the test suite
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test bench lint setup clean broker browser

$(STAMP): pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[dev]'
	touch $(STAMP)

setup: $(STAMP)

demo: $(STAMP)
	$(BIN)/gcs plan missions/navigation_pentagon.yaml
	$(BIN)/gcs fly missions/navigation_pentagon.yaml --plot --log flights
	@echo "replay it in the browser: $(BIN)/gcs view flights/navigation_pentagon.jsonl"

# The tests run a real MQTT broker: install mosquitto if it is missing (as root, from Debian).
broker:
	@command -v mosquitto >/dev/null || [ -x /usr/sbin/mosquitto ] || \
	  if [ "$$(id -u)" = 0 ]; then apt-get update -qq && apt-get install -y -qq mosquitto >/dev/null; \
	  else echo "the tests need mosquitto: sudo apt-get install mosquitto" >&2; exit 1; fi

# The web console's tests drive a real headless Chromium: install it (as root, from Debian).
browser:
	@[ -x /usr/bin/chromium ] && [ -x /usr/bin/chromedriver ] || \
	  if [ "$$(id -u)" = 0 ]; then apt-get update -qq && \
	    apt-get install -y -qq chromium chromium-driver >/dev/null; \
	  else echo "the tests need chromium: sudo apt-get install chromium chromium-driver" >&2; exit 1; fi

test: $(STAMP) broker browser
	$(BIN)/ruff check .
	$(BIN)/mypy
	$(BIN)/python -m pytest -m "not realtime" -n 2
	$(BIN)/python -m pytest -m realtime

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/mypy

# Every benchmark (several minutes); QUICK=1 for a short run of each.
bench: $(STAMP) browser broker
	@for f in bench/[!_]*.py; do echo "== $$f"; $(BIN)/python $$f $(if $(QUICK),--quick) || exit 1; done

clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache
