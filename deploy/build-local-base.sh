#!/usr/bin/env bash
# A Debian bookworm base image made on this machine, for hosts that cannot pull from an image registry:
#
#   deploy/build-local-base.sh [IMAGE]      # default IMAGE: downwind-local-base:bookworm
#
# mmdebstrap builds a minimal root file system (python3, python3-venv, ca-certificates) from the
# Debian mirror the host's apt uses, and `docker import` makes it an image.  The tarball is cached
# under $DOWNWIND_STACK_CACHE (default /var/cache/downwind-stack), keyed by what it contains and
# kept for a week, so a second run imports it in seconds instead of bootstrapping again (about 30-60 s).
# The Dockerfiles take the result with `--build-arg PYTHON_IMAGE=...` or `--build-arg BASE_IMAGE=...`.
set -euo pipefail

image="${1:-downwind-local-base:bookworm}"
suite=bookworm
include=python3,python3-venv,ca-certificates
cache_dir="${DOWNWIND_STACK_CACHE:-/var/cache/downwind-stack}"
tarball="$cache_dir/rootfs-$suite-minbase-$(printf '%s' "$include" | sha256sum | cut -c1-12).tar"

if docker image inspect "$image" >/dev/null 2>&1; then
    echo "local base: $image is already there"
    exit 0
fi

mkdir -p "$cache_dir"
if [[ -s "$tarball" ]] && [[ -z "$(find "$tarball" -mtime +7 -print)" ]]; then
    echo "local base: reusing $tarball"
else
    command -v mmdebstrap >/dev/null || {
        echo "local base: installing mmdebstrap"
        apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq mmdebstrap >/dev/null
    }
    echo "local base: bootstrapping Debian $suite ($include) into $tarball"
    # Written beside the target and renamed, so an interrupted run leaves no half tarball to reuse.
    mmdebstrap --quiet --format=tar --variant=minbase --include="$include" "$suite" "$tarball.part"
    mv "$tarball.part" "$tarball"
fi

# The same defaults as Debian's own images; python3 is /usr/bin/python3.
docker import \
    --change 'ENV PATH=/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin' \
    --change 'ENV LANG=C.UTF-8' \
    --change 'CMD ["/bin/bash"]' \
    "$tarball" "$image" >/dev/null
echo "local base: imported $image"
