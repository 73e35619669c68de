#!/usr/bin/env bash
# Streams a 256 MiB uint16 volume under --memory-limit 64M and checks the peak resident set
# size (GNU time) stays under the limit. The limit covers the whole process: the engine keeps
# 24 MiB of it for code, libraries and buffers (kReservedBytes), so no further allowance is
# added here; measured peak on the development machine: about 32 MiB.
# Usage: streaming_memory.sh SHARPCT
set -euo pipefail
sharpct="$1"
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
"$sharpct" synth flange -o "$work/long.nrrd" --dims 128,256,4096 --dtype uint16 --noise 20 --no-exact >/dev/null
size=$(stat -c %s "$work/long.nrrd")
limit=$((64 * 1024 * 1024))
[ "$size" -gt $((4 * limit)) ] || { echo "volume too small: $size bytes"; exit 1; }
/usr/bin/time -v "$sharpct" run "$work/long.nrrd" --memory-limit 64M -o "$work/out" \
    --write features,vertices -q 2> "$work/time.txt"
rss_kb=$(sed -n 's/.*Maximum resident set size (kbytes): //p' "$work/time.txt")
rss=$((rss_kb * 1024))
features=$(sed -n 's/.*"features": \([0-9]*\).*/\1/p' "$work/out/summary.json" | head -1)
echo "volume $((size >> 20)) MiB, limit $((limit >> 20)) MiB, peak RSS $((rss >> 20)) MiB, features $features"
[ "$features" -gt 0 ] || { echo "no features found"; exit 1; }
[ "$rss" -le "$limit" ] || { echo "peak RSS over the limit"; exit 1; }
