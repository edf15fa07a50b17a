# The two commands: `make run` and `make test`. Both set up .venv first when needed.
VENV := .venv
PY := $(VENV)/bin/python
# Tests pick their own ROS_DOMAIN_ID; keep discovery on this machine.
export ROS_AUTOMATIC_DISCOVERY_RANGE ?= LOCALHOST

.PHONY: setup run test bench clean
setup:
	@./scripts/bootstrap.sh

run: setup
	$(VENV)/bin/wpmec run $(ARGS)

test: setup
	$(PY) -m pytest -q tests $(PYTEST_ARGS)

bench: setup
	$(PY) tests/benchmarks/bench_env.py

clean:
	rm -rf $(VENV) runs build install log ros_ws/build ros_ws/install ros_ws/log
