#!/usr/bin/env bash
# Make a container engine usable for `make test-containers`: install Debian's docker.io (and
# docker-compose, debootstrap) when missing, start dockerd when none runs, and check that a
# container really runs (a tiny image of the host's /bin/true).
#
# Exit 0: ready. Exit 3: no container engine can run here, with the reason on stdout (the caller
# skips). Any other exit: an error (e.g. apt failed), which the caller must not hide.
set -uo pipefail
DOCKER=${DOCKER:-docker}
DOCKERD_LOG=${DOCKERD_LOG:-/var/log/wpmec-dockerd.log}
cannot() { echo "engine: no container engine can run here: $*"; exit 3; }

missing=()
command -v dockerd >/dev/null || missing+=(docker.io)
command -v debootstrap >/dev/null || missing+=(debootstrap)
if ! $DOCKER compose version >/dev/null 2>&1 && ! command -v docker-compose >/dev/null; then
  missing+=(docker-compose)
fi
if [ ${#missing[@]} -gt 0 ]; then
  [ "$(id -u)" = 0 ] || cannot "not root, and ${missing[*]} not installed"
  command -v apt-get >/dev/null || cannot "no apt-get to install ${missing[*]}"
  echo "engine: apt-get install ${missing[*]}"
  apt-get update -q >/dev/null && DEBIAN_FRONTEND=noninteractive apt-get install -y -q "${missing[@]}" >/dev/null \
    || { echo "engine: apt-get install ${missing[*]} failed" >&2; exit 1; }
fi
command -v "$DOCKER" >/dev/null || { echo "engine: no docker client ($DOCKER)" >&2; exit 1; }

if ! $DOCKER info >/dev/null 2>&1; then
  [ "$(id -u)" = 0 ] || cannot "no docker daemon answers and this user (not root) cannot start one"
  if pgrep -x dockerd >/dev/null; then
    echo "engine: a dockerd runs but does not answer yet; waiting"
  else
    echo "engine: starting dockerd (log: $DOCKERD_LOG)"
    # setsid: the daemon outlives this script and make's process group
    setsid dockerd --storage-driver=overlay2 > "$DOCKERD_LOG" 2>&1 < /dev/null &
  fi
  for _ in $(seq 60); do
    $DOCKER info >/dev/null 2>&1 && break
    pgrep -x dockerd >/dev/null || cannot "dockerd exited: $(tail -3 "$DOCKERD_LOG" | tr '\n' ' ')"
    sleep 0.5
  done
  $DOCKER info >/dev/null 2>&1 || cannot "dockerd did not answer within 30 s: $(tail -3 "$DOCKERD_LOG" | tr '\n' ' ')"
fi

# Can a container run at all (namespaces, cgroups, overlay)? A one-file image, no registry.
probe=wpmec-engine-probe:1
true_bin=$(readlink -f "$(type -P true)")
libs=$(ldd "$true_bin" | grep -o '/[^ ]*' | sort -u)
$DOCKER rmi -f "$probe" >/dev/null 2>&1
# shellcheck disable=SC2086
tar -chf - "$true_bin" $libs 2>/dev/null | $DOCKER import - "$probe" >/dev/null \
  || { echo "engine: docker import of the probe image failed" >&2; exit 1; }
out=$($DOCKER run --rm "$probe" "$true_bin" 2>&1) \
  || cannot "a container does not start: $out"
echo "engine: ready ($($DOCKER version -f 'client {{.Client.Version}}, server {{.Server.Version}}' 2>/dev/null))"
