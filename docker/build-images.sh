#!/usr/bin/env bash
# Build the two images of docker/Dockerfile, wpmec:slim and wpmec:torch, from the base image
# (scripts/container-base.sh) and the wheelhouse (docker/wheelhouse.sh); `make image` runs all
# three. Docker's layer cache makes a rebuild without changes take seconds.
#
# The build context is a tar stream of exactly what the Dockerfile copies (requirements.txt,
# ros_ws/src without build products, docker/ with the wheelhouse): no .dockerignore needed, and
# the legacy builder and BuildKit get the same files. BuildKit is used where the docker client
# has it (buildx, or a 20.10 client with its daemon's built-in BuildKit), else the legacy builder.
set -euo pipefail
cd "$(dirname "$0")/.."
DOCKER=${DOCKER:-docker}
BASE_IMAGE=${BASE_IMAGE:-wpmec-base:bookworm}
IMAGE=${IMAGE:-wpmec}
[ "$(cat docker/wheelhouse/.requirements.sha256 2>/dev/null)" = "$(sha256sum requirements.txt | cut -d' ' -f1)" ] \
  || { echo "build-images: docker/wheelhouse/ is missing or older than requirements.txt (docker/wheelhouse.sh)" >&2; exit 1; }
$DOCKER image inspect "$BASE_IMAGE" >/dev/null 2>&1 || { echo "build-images: no $BASE_IMAGE (scripts/container-base.sh)" >&2; exit 1; }

if [ -z "${DOCKER_BUILDKIT:-}" ]; then
  if $DOCKER buildx version >/dev/null 2>&1; then
    export DOCKER_BUILDKIT=1
  else
    client=$($DOCKER version -f '{{.Client.Version}}' 2>/dev/null || echo 0)
    # clients before 23 run BuildKit in the daemon without buildx; later ones need buildx
    if [ "${client%%.*}" -lt 23 ] 2>/dev/null; then export DOCKER_BUILDKIT=1; else export DOCKER_BUILDKIT=0; fi
  fi
fi

context() {
  tar -c --exclude='*.egg-info' --exclude=__pycache__ --exclude='*.pyc' \
      --exclude='ros_ws/src/*/build' --exclude='ros_ws/src/*/install' --exclude='ros_ws/src/*/log' \
      requirements.txt ros_ws/src docker
}
# One snapshot of the sources for both images: they share the build stage (its cache).
snapshot=$(mktemp /tmp/wpmec-context.XXXXXX.tar)
trap 'rm -f "$snapshot"' EXIT
context > "$snapshot"
for target in slim torch; do
  start=$(date +%s)
  $DOCKER build -q --force-rm -f docker/Dockerfile --build-arg "BASE_IMAGE=$BASE_IMAGE" \
      --target "$target" -t "$IMAGE:$target" - < "$snapshot" >/dev/null
  size=$($DOCKER image inspect -f '{{.Size}}' "$IMAGE:$target")
  echo "build-images: $IMAGE:$target in $(( $(date +%s) - start )) s, $(( size / 1000000 )) MB (DOCKER_BUILDKIT=$DOCKER_BUILDKIT)"
done
