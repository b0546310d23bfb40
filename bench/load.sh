#!/usr/bin/env bash
# Load benchmark of the model server on loopback: model and texture downloads with 64 concurrent connections,
# and the same for 304 revalidations (If-None-Match with the ETag). Prints wrk's requests/s and latency
# percentiles. Needs `wrk` (Debian package `wrk`). Run: bash bench/load.sh [seconds per run, default 10]
# The load generator shares the machine's 2 cores with the server: compare ratios from one run.
set -euo pipefail
cd "$(dirname "$0")/.."
secs=${1:-10}
command -v wrk >/dev/null || { echo "wrk is not installed: apt-get install -y wrk"; exit 1; }
cargo build --release --quiet --bin gazeskin
data=$(mktemp -d)
port=18080
./target/release/gazeskin serve --addr 127.0.0.1:$port --data-dir "$data" >/dev/null 2>&1 &
pid=$!
trap 'kill $pid 2>/dev/null; wait $pid 2>/dev/null; rm -rf "$data"' EXIT
base=http://127.0.0.1:$port
for _ in $(seq 1 600); do
  curl -sf "$base/api/subjects/default" >/dev/null 2>&1 && break
  sleep 0.1
done
curl -sf "$base/api/subjects/default" >/dev/null || { echo "default subject was not built"; exit 1; }
model_etag=$(curl -sfI "$base/api/subjects/default/model" | tr -d '\r' | sed -n 's/^etag: //Ip')
tex=$base/api/subjects/default/textures/skull_depth.png
tex_etag=$(curl -sfI "$tex" | tr -d '\r' | sed -n 's/^etag: //Ip')
model_bytes=$(curl -sf "$base/api/subjects/default/model" | wc -c)
tex_bytes=$(curl -sf "$tex" | wc -c)
echo "model: $model_bytes bytes, skull_depth.png: $tex_bytes bytes; wrk -t2 -c64 -d${secs}s --latency"
echo
echo "| request | requests/s | p50 | p99 | transfer/s |"
echo "| --- | --- | --- | --- | --- |"
run() {
  local name=$1; shift
  local out
  out=$(wrk -t2 -c64 -d"${secs}s" --latency "$@")
  local rps p50 p99 xfer
  rps=$(echo "$out" | awk '/Requests\/sec/ {print $2}')
  p50=$(echo "$out" | awk '$1=="50%" {print $2}')
  p99=$(echo "$out" | awk '$1=="99%" {print $2}')
  xfer=$(echo "$out" | awk '/Transfer\/sec/ {print $2}')
  echo "| $name | $rps | $p50 | $p99 | $xfer |"
}
run "model download (200)" "$base/api/subjects/default/model"
run "model revalidation (304)" -H "If-None-Match: $model_etag" "$base/api/subjects/default/model"
run "texture download (200)" "$tex"
run "texture revalidation (304)" -H "If-None-Match: $tex_etag" "$tex"
run "model download, brotli (200)" -H "Accept-Encoding: br" "$base/api/subjects/default/model"
