#!/usr/bin/env bash
# Makes a local stand-in for docker.io/library/python:3.11-slim, for machines
# that reach no image registry: Debian bookworm's own Python 3.11 (minbase),
# with `python` on PATH as in the real image, imported under the real name.
set -euo pipefail
. "$(dirname "$0")/container-engine.sh"

command -v debootstrap >/dev/null || { apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq debootstrap >/dev/null; }
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
root=$work/root

debootstrap --variant=minbase --include=python3,python3-venv,ca-certificates bookworm "$root" >"$work/log" 2>&1 \
  || { tail -20 "$work/log"; exit 1; }
ln -s /usr/bin/python3 "$root/usr/local/bin/python"
# Trust what this machine trusts (its local CAs), so pip in a build reaches
# PyPI as pip on the host does.
if compgen -G '/usr/local/share/ca-certificates/*.crt' >/dev/null; then
  cp /usr/local/share/ca-certificates/*.crt "$root/usr/local/share/ca-certificates/"
  chroot "$root" update-ca-certificates >>"$work/log" 2>&1 || { tail -20 "$work/log"; exit 1; }
fi
# Without apt's downloads and lists, as slim images are.
tar -C "$root" --exclude='./var/cache/apt/archives/*.deb' --exclude='./var/lib/apt/lists/*' -c . \
  | engine import \
      --change 'ENV PATH=/usr/local/bin:/usr/local/sbin:/usr/sbin:/usr/bin:/sbin:/bin' \
      --change 'ENV LANG=C.UTF-8' \
      --change 'CMD ["python3"]' \
      - "$BASE_IMAGE" >>"$work/log" 2>&1 || { tail -20 "$work/log"; exit 1; }
echo "made the stand-in $BASE_IMAGE"
