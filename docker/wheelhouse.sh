#!/usr/bin/env bash
# Fill docker/wheelhouse/ (git-ignored) with a wheel of every pin of requirements.txt and their
# dependencies, using the host's pip: inside a container pip cannot reach the package index, so
# docker/Dockerfile installs from here with --no-index. An sdist (empy) becomes a wheel here with
# `pip wheel --no-deps`. Cached: nothing to do while requirements.txt is unchanged.
#
#   docker/wheelhouse.sh [PYTHON]       # PYTHON: the host python whose pip is used (python3)
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${1:-python3}
DIR=docker/wheelhouse
STAMP=$DIR/.requirements.sha256
want=$(sha256sum requirements.txt | cut -d' ' -f1)
if [ -f "$STAMP" ] && [ "$(cat "$STAMP")" = "$want" ]; then
  echo "wheelhouse: $DIR is up to date ($(ls "$DIR" | wc -l) files)"
  exit 0
fi
start=$(date +%s)
# from scratch: wheels of an earlier requirements.txt could be picked for an unpinned dependency
rm -rf "$DIR"
mkdir -p "$DIR"
# The image's python is Debian bookworm's 3.11: the host's must be 3.11 for its wheels to fit.
"$PY" -c 'import sys; v = sys.version_info[:2]; sys.exit(0 if v == (3, 11) else f"wheelhouse: {sys.executable} is {v[0]}.{v[1]}, the image has 3.11")'
"$PY" -m pip download -q --disable-pip-version-check -d "$DIR" -r requirements.txt
shopt -s nullglob
for sdist in "$DIR"/*.tar.gz "$DIR"/*.zip; do
  "$PY" -m pip wheel -q --disable-pip-version-check --no-deps -w "$DIR" "$sdist"
  rm -f "$sdist"
done
echo "$want" > "$STAMP"
echo "wheelhouse: $(ls "$DIR" | wc -l) files, $(du -sm "$DIR" | cut -f1) MB in $(( $(date +%s) - start )) s"
