# The two commands: `make run` and `make test`. Both set up .venv first when needed.
VENV := .venv
PY := $(VENV)/bin/python
# Tests pick their own ROS_DOMAIN_ID; keep discovery on this machine.
export ROS_AUTOMATIC_DISCOVERY_RANGE ?= LOCALHOST

.PHONY: setup run test bench clean base-image wheelhouse image test-containers
setup:
	@./scripts/bootstrap.sh

run: setup
	$(VENV)/bin/wpmec run $(ARGS)

test: setup
	$(PY) -m pytest -q tests --ignore=tests/containers $(PYTEST_ARGS)

bench: setup
	$(PY) tests/benchmarks/bench_env.py

clean:
	rm -rf $(VENV) runs build install log ros_ws/build ros_ws/install ros_ws/log

# Containers (docs/containers.md): a Debian base image made with debootstrap, a wheelhouse filled
# by the host's pip, then the images wpmec:slim and wpmec:torch of docker/Dockerfile. Each step
# is cached.
base-image:
	nice -n 10 ./scripts/container-base.sh

wheelhouse: setup
	nice -n 10 ./docker/wheelhouse.sh $(PY)

image: base-image wheelhouse
	nice -n 10 ./docker/build-images.sh

# The node graph as containers (tests/containers/): installs docker.io and starts dockerd when
# needed (root); skips, saying why, only when no container engine can run here.
test-containers: setup
	@rc=0; ./docker/engine.sh || rc=$$?; \
	if [ $$rc = 3 ]; then echo "test-containers: SKIPPED (see above)"; exit 0; fi; \
	[ $$rc = 0 ] || exit $$rc; \
	$(MAKE) --no-print-directory image && \
	timeout 1800 $(PY) -m pytest -q tests/containers $(PYTEST_ARGS)
