# Sourced by the container scripts: defines `engine`, the container engine to
# use, ENGINE_BUILD_FLAGS, and BASE_IMAGE (the Dockerfile's base). Docker
# where an engine answers; podman otherwise (the project's machines have a
# docker client but no engine), installed from Debian if missing.

if docker info >/dev/null 2>&1; then
  ENGINE=docker
  ENGINE_BUILD_FLAGS=()
else
  ENGINE=podman
  if ! command -v podman >/dev/null || ! [ -x /usr/sbin/runc ]; then
    timeout 600 apt-get update -qq && DEBIAN_FRONTEND=noninteractive timeout 600 apt-get install -y -qq podman runc >/dev/null
  fi
  # runc, cgroupfs, the host's network: the settings that work on the
  # project's machines (no systemd there), in one file.
  export CONTAINERS_CONF="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)/containers.conf"
  # No registry is reachable: never pull. The docker format keeps HEALTHCHECK
  # (OCI images have no field for it). No layer cache: leave no images behind.
  ENGINE_BUILD_FLAGS=(--pull=never --format docker --layers=false)
fi
if [ "$ENGINE" = podman ]; then
  # Without systemd podman schedules no health checks (scripts run them with
  # `podman healthcheck run`) and says so as an error at every start and stop.
  engine() { podman "$@" 2> >(grep -v 'unable to get systemd connection' >&2); }
else
  engine() { docker "$@"; }
fi
BASE_IMAGE=docker.io/library/python:3.11-slim
