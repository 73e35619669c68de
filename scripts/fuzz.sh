#!/usr/bin/env bash
# Fuzzes every header parser with libFuzzer (Debian's clang), AddressSanitizer and
# UndefinedBehaviorSanitizer on, for SECONDS each (default 60), from fuzz/corpus/<target>.
# Inputs that reach new code are kept in build-fuzz/corpus/<target>; a finding is written to
# build-fuzz/findings/ and stops that target (replay it with the target: build-fuzz/fuzz/
# fuzz_<target> FILE). Copy a finding, once fixed, into fuzz/corpus/<target>: ctest replays
# every corpus file (label "fuzz").
#     scripts/fuzz.sh [SECONDS] [TARGET...]     targets: nrrd metaimage vgi hdf5 tiff raw_options config
set -euo pipefail
cd "$(dirname "$0")/.."
seconds="${1:-60}"
shift || true
targets=("$@")
[ ${#targets[@]} -gt 0 ] || targets=(nrrd metaimage vgi hdf5 tiff raw_options config)
scripts/install-deps.sh
if ! command -v clang++ >/dev/null; then
  SUDO=""; [ "$(id -u)" -eq 0 ] || SUDO="sudo"
  $SUDO apt-get install -y -qq --no-install-recommends clang >/dev/null
fi
cmake -S . -B build-fuzz -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo \
  -DCMAKE_C_COMPILER=clang -DCMAKE_CXX_COMPILER=clang++ -DSHARPCT_SANITIZE=address,undefined \
  -DSHARPCT_FUZZ_ENGINE=libfuzzer -DSHARPCT_BUILD_TESTS=OFF -DSHARPCT_BUILD_BENCH=OFF >/dev/null
cmake --build build-fuzz -j "$(nproc)" --target "${targets[@]/#/fuzz_}"
mkdir -p build-fuzz/findings
status=0
for t in "${targets[@]}"; do
  mkdir -p "build-fuzz/corpus/$t"
  echo "sharpct fuzz: $t for ${seconds} s" >&2
  # halt_on_error: UBSan findings count as crashes. Each input gets 10 s and 2 GiB.
  # allocator_may_return_null: a size field of a corrupt file makes libhdf5 ask malloc for
  # exabytes; it handles the null that glibc returns (the run then fails with "memory
  # allocation failed"), so ASan must return null too rather than abort. libhdf5 also
  # reserves a few GB for such a size before it finds the size past the file's end, without
  # touching it: the malloc limit sits above that, the RSS limit catches real growth.
  UBSAN_OPTIONS=halt_on_error=1:print_stacktrace=1 ASAN_OPTIONS=detect_leaks=0:allocator_may_return_null=1 \
    TMPDIR="$(pwd)/build-fuzz" "build-fuzz/fuzz/fuzz_$t" -max_total_time="$seconds" -timeout=10 \
    -rss_limit_mb=2048 -malloc_limit_mb=8192 -print_final_stats=1 -artifact_prefix="build-fuzz/findings/$t-" \
    "build-fuzz/corpus/$t" "fuzz/corpus/$t" 2>"build-fuzz/fuzz-$t.log" || status=1
  grep -a -E "^stat::number_of_executed_units|^stat::peak_rss_mb|ERROR|SUMMARY" "build-fuzz/fuzz-$t.log" >&2 || true
done
exit $status
