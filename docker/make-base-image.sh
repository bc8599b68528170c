#!/usr/bin/env bash
# Builds a local base image (Debian + Python 3.11 + gcc + tc) for engines with no registry.
#
# A Debian rootfs is made with debootstrap from the mirror this machine's apt already uses
# and turned into an image with `docker import`. The tag is a hash of what goes into the
# rootfs (this script, suite, packages), so repeated runs reuse the image. Prints the tag.
#   BASE_IMAGE=$(docker/make-base-image.sh) && docker build --build-arg BASE_IMAGE=$BASE_IMAGE .
set -euo pipefail

suite=${COSIM_BASE_SUITE:-}
if [ -z "$suite" ]; then
  # shellcheck disable=SC1091
  suite=$(. /etc/os-release && echo "${VERSION_CODENAME:-bookworm}")
fi
# python3-venv brings ensurepip (pip in the image's venv); gcc + libc6-dev build the FMU;
# iproute2 is tc for the netem override.
packages=${COSIM_BASE_PACKAGES:-python3,python3-venv,gcc,libc6-dev,iproute2}
arch=$(dpkg --print-architecture)
hash=$( { cat "$0"; echo "$suite $packages $arch"; } | sha256sum | cut -c1-16)
tag=${COSIM_BASE_REPO:-cosim-base}:$hash

if docker image inspect "$tag" >/dev/null 2>&1; then
  echo "base image $tag is cached" >&2
  echo "$tag"
  exit 0
fi

# The mirror the machine is configured with: the first apt source (one-line or deb822) that
# serves $suite. Read at run time, never stored.
mirror=${COSIM_BASE_MIRROR:-}
if [ -z "$mirror" ]; then
  mirror=$(cat /etc/apt/sources.list /etc/apt/sources.list.d/*.list 2>/dev/null \
    | awk -v s="$suite" '$1 == "deb" { i = 2; if ($2 ~ /^\[/) { while ($i !~ /\]$/) i++; i++ }
                                       if ($(i + 1) == s) { print $i; exit } }' || true)
fi
if [ -z "$mirror" ]; then
  mirror=$(cat /etc/apt/sources.list.d/*.sources 2>/dev/null | awk -v s="$suite" '
    function flush() { if (uris != "" && (" " suites " ") ~ (" " s " ")) { print uris; found = 1 }
                       uris = ""; suites = "" }
    /^[[:space:]]*$/ { flush(); if (found) exit; next }
    /^URIs:/ { uris = $2 }
    /^Suites:/ { $1 = ""; suites = $0 }
    END { if (!found) flush() }' | head -1 || true)
fi
if [ -z "$mirror" ]; then
  echo "error: no apt source for suite $suite in /etc/apt; set COSIM_BASE_MIRROR" >&2
  exit 1
fi

if ! command -v debootstrap >/dev/null; then
  echo "installing debootstrap" >&2
  apt-get install -y debootstrap >&2 || { apt-get update >&2 && apt-get install -y debootstrap >&2; }
fi

work=$(mktemp -d "${TMPDIR:-/var/tmp}/cosim-base.XXXXXX")
trap 'rm -rf "$work"' EXIT
echo "debootstrap $suite from $mirror with $packages (a few minutes)" >&2
debootstrap --variant=minbase --include="$packages" "$suite" "$work/root" "$mirror" >&2
# Nothing of the build host or the package cache belongs in the image.
chroot "$work/root" apt-get clean
rm -rf "$work/root/var/lib/apt/lists/"* "$work/root/var/log/"*.log
tar -C "$work/root" --numeric-owner -c . | docker import \
  --change 'ENV PATH=/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin' \
  --change 'ENV LANG=C.UTF-8' --change 'CMD ["/bin/bash"]' \
  --message "cosim base: debootstrap $suite $packages" - "$tag" >&2
echo "$tag"
