#!/usr/bin/env bash
# Container smoke test: build the image from this checkout, run it on a named
# volume, drive 20 steps into it with slam-drive, replace the container by a
# new one on the same volume, and check that the estimate survived exactly.
# Removes what it made (container, image, volume, a stand-in base), also on
# failure; docker keeps its build cache, as after any build. Traffic stays on loopback: the container shares the host's network
# and the service binds 127.0.0.1. Every wait has a time limit.
set -euo pipefail
began=$SECONDS
repo=$(cd "$(dirname "$0")/.." && pwd)
. "$repo/scripts/container-engine.sh"

tag=smoke-$$
image=localhost/slam-service:$tag
name=slam-$tag
volume=slam-$tag
work=$(mktemp -d)
made_base=

say() { printf 'container-smoke [%3ds] %s\n' $((SECONDS - began)) "$*"; }
timed() {  # timed LABEL COMMAND...: run it, print how long it took
  local label=$1 t=$SECONDS
  shift
  "$@" || return
  say "$label: $((SECONDS - t))s"
}

cleanup() {
  local status=$?
  set +e
  if ((status != 0)); then
    say "FAILED; the container's last output:"
    engine logs "$name" 2>&1 | tail -n 40
  fi
  engine rm -f -v "$name" >/dev/null 2>&1
  engine volume rm -f "$volume" >/dev/null 2>&1
  engine rmi -f "$image" >/dev/null 2>&1
  # Not forced: what another run built on it (or runs from it) is left alone.
  [ -z "$made_base" ] || engine rmi "$BASE_IMAGE" >/dev/null 2>&1
  rm -rf "$work"
  say "removed what it made"
  exit "$status"
}
trap cleanup EXIT
trap 'exit 130' INT TERM

build() {
  timeout 1200 "$ENGINE" build "${ENGINE_BUILD_FLAGS[@]}" --network=host -t "$image" "$repo" \
    >"$work/build.log" 2>&1 || { tail -n 40 "$work/build.log"; return 1; }
}

wait_healthy() {  # up to 60 s
  local i
  for ((i = 0; i < 60; i++)); do
    # Podman needs systemd to run health checks on schedule: run them here.
    if [ "$ENGINE" = podman ]; then podman healthcheck run "$name" >/dev/null 2>&1 || true; fi
    [ "$(engine inspect --format '{{.State.Health.Status}}' "$name")" = healthy ] && return 0
    [ "$(engine inspect --format '{{.State.Running}}' "$name")" = true ] || { say "the container stopped"; return 1; }
    sleep 1
  done
  say "not healthy after 60 s"
  return 1
}

start() {
  engine run -d --name "$name" --network=host -v "$volume:/data" \
    -e SLAM_HOST=127.0.0.1 -e SLAM_PORT="$port" --health-interval=1s "$image" >/dev/null \
    && wait_healthy
}

stop() { engine stop -t 20 "$name" >/dev/null; }

drive() {
  timeout 120 "$slam_drive" --url "$url" --steps 20 --seed 0 --report "$work/drive.json" \
    >"$work/drive.log" || { cat "$work/drive.log"; return 1; }
}

get() {  # get PATH: the service's answer
  python3 -c 'import sys, urllib.request; print(urllib.request.urlopen(sys.argv[1], timeout=10).read().decode())' "$url$1"
}

say "engine: $ENGINE, ready"
if ! engine image inspect "$BASE_IMAGE" >/dev/null 2>&1; then
  timed "made a stand-in $BASE_IMAGE (none here, no registry)" timeout 600 bash "$repo/scripts/make-standin-base.sh"
  made_base=1
fi
timed "built $image" build

# slam-drive of this checkout: from the venv we run in (CI's), the checkout's
# .venv, or a new venv here.
slam_drive=
for venv in "${VIRTUAL_ENV:-}" "$repo/.venv"; do
  if [ -n "$venv" ] && [ -x "$venv/bin/slam-drive" ]; then slam_drive=$venv/bin/slam-drive && break; fi
done
if [ -z "$slam_drive" ]; then
  timed "installed the checkout into a temporary venv, for slam-drive" \
    bash -c 'python3 -m venv "$1" && "$1/bin/python" -m pip install -qq "$2"' _ "$work/venv" "$repo"
  slam_drive=$work/venv/bin/slam-drive
fi

port=$(python3 -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')
url=http://127.0.0.1:$port

engine volume create "$volume" >/dev/null
timed "started, healthy on $url" start
timed "drove 20 steps" drive
id=$(get /sessions | python3 -c 'import json, sys; s = json.load(sys.stdin); assert len(s) == 1, s; print(s[0]["id"])')
get "/sessions/$id/estimate" >"$work/before.json"

# A new container on the same volume: the sessions live in the volume alone.
timed "stopped (SIGTERM)" stop
code=$(engine inspect --format '{{.State.ExitCode}}' "$name")
[ "$code" = 0 ] || { say "the service exited with $code on SIGTERM"; exit 1; }
engine rm "$name" >/dev/null
timed "restarted on the same volume, healthy" start
get "/sessions/$id/estimate" >"$work/after.json"

python3 - "$work/before.json" "$work/after.json" <<'PY'
import json, sys
before, after = (json.load(open(path)) for path in sys.argv[1:])
assert before["steps"] == 20, f"expected 20 steps, the service has {before['steps']}"
assert after == before, f"the estimate changed across the restart:\nbefore {before}\nafter  {after}"
PY
say "PASSED: the estimate after 20 steps survived the restart exactly"
echo "container-smoke: 1 passed, 0 failed"  # the closing line CI reads
