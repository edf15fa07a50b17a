#!/usr/bin/env bash
# The base image of docker/Dockerfile, made without an image registry: a Debian bookworm minbase
# root file system from the Debian mirror this machine's apt is configured with (debootstrap),
# imported as a docker image. Cached: does nothing when the image exists (FORCE=1 rebuilds).
#
#   scripts/container-base.sh            # -> wpmec-base:bookworm
#   BASE_IMAGE=mybase:1 DEBIAN_MIRROR=http://ftp.de.debian.org/debian scripts/container-base.sh
#
# Needs root (debootstrap), debootstrap and a running docker daemon. About 4.5 min, ~200 MB.
set -euo pipefail
BASE_IMAGE=${BASE_IMAGE:-wpmec-base:bookworm}
SUITE=bookworm
DOCKER=${DOCKER:-docker}

if [ "${FORCE:-0}" != 1 ] && $DOCKER image inspect "$BASE_IMAGE" >/dev/null 2>&1; then
  echo "container-base: $BASE_IMAGE exists (FORCE=1 rebuilds it)"
  exit 0
fi
command -v debootstrap >/dev/null || { echo "container-base: debootstrap missing (apt-get install -y debootstrap)" >&2; exit 1; }

# The apt sources of this machine that serve $SUITE (one-line and deb822 formats), as
# "URI SUITE COMPONENTS" lines: the first one's URI is the mirror for debootstrap, all of them
# (bookworm-updates, bookworm-security) become the image's sources.list.
sources=$(python3 - "$SUITE" <<'EOF'
import glob, sys
suite = sys.argv[1]
out = []
files = glob.glob("/etc/apt/sources.list") + sorted(glob.glob("/etc/apt/sources.list.d/*"))
for path in files:
    text = open(path, encoding="utf-8", errors="replace").read()
    if path.endswith(".sources"):
        for stanza in text.split("\n\n"):
            f = {}
            for line in stanza.splitlines():
                if line.strip().startswith("#") or ":" not in line:
                    continue
                k, v = line.split(":", 1)
                f[k.strip().lower()] = v.split()
            if "deb" not in f.get("types", []) or f.get("enabled", ["yes"])[0] == "no":
                continue
            for uri in f.get("uris", []):
                for s in f.get("suites", []):
                    out.append((uri, s, f.get("components", ["main"])))
    elif path.endswith(".list"):
        for line in text.splitlines():
            words = line.split("#", 1)[0].split()
            if words[:1] != ["deb"]:
                continue
            words = words[1:]
            if words and words[0].startswith("["):   # [arch=... signed-by=...]
                while words and not words[0].endswith("]"):
                    words.pop(0)
                words.pop(0)
            if len(words) >= 2:
                out.append((words[0], words[1], words[2:] or ["main"]))
for uri, s, comps in out:
    if s == suite or s.startswith(suite + "-") or s.startswith(suite + "/"):
        print(uri, s, " ".join(comps))
EOF
)
mirror=${DEBIAN_MIRROR:-$(awk -v s="$SUITE" '$2 == s {print $1; exit}' <<<"$sources")}
[ -n "$mirror" ] || { echo "container-base: no '$SUITE' source in /etc/apt/sources.list*; set DEBIAN_MIRROR" >&2; exit 1; }

root=$(mktemp -d /tmp/wpmec-base.XXXXXX)
trap 'rm -rf "$root"' EXIT
start=$(date +%s)
echo "container-base: debootstrap --variant=minbase $SUITE from $mirror (a few minutes)"
debootstrap --variant=minbase "$SUITE" "$root" "$mirror" > "$root.log" 2>&1 \
  || { tail -20 "$root.log" >&2; echo "container-base: debootstrap failed (log: $root.log)" >&2; exit 1; }
rm -f "$root.log"
# The image's apt sources: this machine's for the suite (updates and security included).
if [ -z "${DEBIAN_MIRROR:-}" ]; then
  awk '{printf "deb %s %s", $1, $2; for (i = 3; i <= NF; i++) printf " %s", $i; print ""}' \
    <<<"$sources" > "$root/etc/apt/sources.list"
fi
rm -rf "$root"/var/cache/apt/archives/*.deb "$root"/var/lib/apt/lists/*
tar -C "$root" -c . | $DOCKER import -c 'CMD ["/bin/bash"]' -m "debootstrap --variant=minbase $SUITE $mirror" - "$BASE_IMAGE" >/dev/null
size=$($DOCKER image inspect -f '{{.Size}}' "$BASE_IMAGE")
echo "container-base: $BASE_IMAGE built in $(( $(date +%s) - start )) s, $(( size / 1000000 )) MB"
