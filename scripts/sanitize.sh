#!/usr/bin/env bash
# Builds and tests sharpct under the sanitizers (gcc): AddressSanitizer + UndefinedBehavior-
# Sanitizer over the whole test suite (build-asan/), ThreadSanitizer over the tests that run
# the engine on several threads (build-tsan/). Suppressions (scripts/ubsan.supp,
# scripts/lsan.supp, scripts/tsan.supp) cover third-party frames only. ThreadSanitizer needs
# an instrumented oneTBB to mean anything: with Debian's, it sees neither TBB's task stealing
# nor the join at the end of a parallel_for, and reports both as races (2026-12-22: 76 of 91
# tests, every report inside TBB's scheduling or across one of its joins, e.g. a reader's
# byte count read after the parallel_for that filled it).
#     scripts/sanitize.sh [asan|tsan|all]      (default all)
set -euo pipefail
cd "$(dirname "$0")/.."
which="${1:-all}"
scripts/install-deps.sh
jobs="$(nproc)"
if [ "$which" = asan ] || [ "$which" = all ]; then
  cmake -S . -B build-asan -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo -DSHARPCT_WERROR=ON \
    -DSHARPCT_SANITIZE=address,undefined -DSHARPCT_BUILD_BENCH=OFF >/dev/null
  cmake --build build-asan -j "$jobs"
  # halt_on_error: an undefined-behaviour report fails its test. Leak checks stay on.
  UBSAN_OPTIONS="halt_on_error=1:print_stacktrace=1:suppressions=$(pwd)/scripts/ubsan.supp" \
  LSAN_OPTIONS="suppressions=$(pwd)/scripts/lsan.supp:print_suppressions=0" \
    ctest --test-dir build-asan --output-on-failure -j "$jobs" --timeout 1800 -LE 'memory|mpi'
  # OpenMPI leaves its plugins' and op tables' allocations at MPI_Finalize (libmpi and
  # dlopened MCA components, whose frames LSan cannot name): the MPI tests run without
  # leak checks; every other ASan and UBSan check stays on.
  UBSAN_OPTIONS="halt_on_error=1:print_stacktrace=1:suppressions=$(pwd)/scripts/ubsan.supp" \
  ASAN_OPTIONS=detect_leaks=0 \
    ctest --test-dir build-asan --output-on-failure -j "$jobs" --timeout 1800 -L mpi
fi
if [ "$which" = tsan ] || [ "$which" = all ]; then
  cmake -S . -B build-tsan -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo -DSHARPCT_WERROR=ON \
    -DSHARPCT_SANITIZE=thread -DSHARPCT_BUILD_BENCH=OFF -DSHARPCT_BUILD_FUZZ=OFF >/dev/null
  cmake --build build-tsan -j "$jobs"
  TSAN_OPTIONS="halt_on_error=1:suppressions=$(pwd)/scripts/tsan.supp" \
    ctest --test-dir build-tsan --output-on-failure -j "$jobs" --timeout 1800 \
      -R '^(Stream|StreamCli|Pipeline|Smooth|Stats|Cli|Shards|SharpctApi)\.'
fi
