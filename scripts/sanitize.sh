#!/usr/bin/env bash
# Builds and tests sharpct under the sanitizers (gcc): AddressSanitizer + UndefinedBehavior-
# Sanitizer (build-asan/) and ThreadSanitizer over the tests that run the engine on several
# threads (build-tsan/, linked with a oneTBB built with ThreadSanitizer from Debian's source,
# scripts/tbb-tsan.sh: with Debian's uninstrumented libtbb every task hand-off reads as a
# race). Suppressions (scripts/ubsan.supp, scripts/lsan.supp, scripts/tsan.supp) cover
# third-party frames only.
#     scripts/sanitize.sh [asan|tsan|all|ci]      (default all)
# asan: the whole suite; tsan: the engine's tests; ci (what .ci/run runs, to fit its time):
# ASan + UBSan over the parsers' tests, the fuzz corpora and the engine's tests, then tsan.
set -euo pipefail
cd "$(dirname "$0")/.."
which="${1:-all}"
scripts/install-deps.sh
jobs="$(nproc)"
# The tests that run the engine on several threads, and (ci) the subsets that fit CI's time:
# the streaming engine's tests in process and through the tool, the readers' and writers'
# tests and the fuzz corpora; the full-size table test is the suite's (minutes under TSan).
engine_tests='/(stream|stream_cli|pipeline|smooth|stats|cli|shard|sharpct)_test'
engine_names='^(Stream|StreamCli|Pipeline|Smooth|Stats|Cli|Shards|SharpctApi)\.'
asan_filter="" asan_skip='memory|mpi'
if [ "$which" = ci ]; then
  engine_tests='/(stream|stream_cli)_test' engine_names='^(Stream|StreamCli)\.'
  asan_filter="/io/|$engine_tests" asan_skip='memory|mpi|install'
fi
slow='^Stream\.Table1FieldsAtFullSizeEqualInCore$'
[ "$which" = ci ] || slow='^$'
# -O1 -g1 (line tables): what the sanitizers' documentation recommends, and under ASan + UBSan
# the engine's flow-graph code compiles 2.3 times faster than at -O2 -g. ci builds no MPI tool.
flags=(-DCMAKE_BUILD_TYPE=RelWithDebInfo "-DCMAKE_CXX_FLAGS_RELWITHDEBINFO=-O1 -g1 -DNDEBUG"
       -DSHARPCT_WERROR=ON -DSHARPCT_BUILD_BENCH=OFF)
if [ "$which" = ci ]; then flags+=(-DSHARPCT_MPI=OFF); else flags+=(-USHARPCT_MPI); fi

if [ "$which" = asan ] || [ "$which" = all ] || [ "$which" = ci ]; then
  cmake -S . -B build-asan -G Ninja "${flags[@]}" -DSHARPCT_SANITIZE=address,undefined \
    "-DSHARPCT_TEST_FILTER=$asan_filter" >/dev/null
  cmake --build build-asan -j "$jobs"
  # halt_on_error: an undefined-behaviour report fails its test. Leak checks stay on.
  UBSAN_OPTIONS="halt_on_error=1:print_stacktrace=1:suppressions=$(pwd)/scripts/ubsan.supp" \
  LSAN_OPTIONS="suppressions=$(pwd)/scripts/lsan.supp:print_suppressions=0" \
    ctest --test-dir build-asan --output-on-failure -j "$jobs" --timeout 1800 -LE "$asan_skip" -E "$slow"
  # OpenMPI leaves its plugins' and op tables' allocations at MPI_Finalize (libmpi and
  # dlopened MCA components, whose frames LSan cannot name): the MPI tests run without
  # leak checks; every other ASan and UBSan check stays on.
  if [ "$which" != ci ]; then
    UBSAN_OPTIONS="halt_on_error=1:print_stacktrace=1:suppressions=$(pwd)/scripts/ubsan.supp" \
    ASAN_OPTIONS=detect_leaks=0 \
      ctest --test-dir build-asan --output-on-failure -j "$jobs" --timeout 1800 -L mpi
  fi
fi
if [ "$which" = tsan ] || [ "$which" = all ] || [ "$which" = ci ]; then
  tbb="$(scripts/tbb-tsan.sh)"
  cmake -S . -B build-tsan -G Ninja "${flags[@]}" -DSHARPCT_SANITIZE=thread -DSHARPCT_BUILD_FUZZ=OFF \
    "-DTBB_DIR=$tbb/lib/cmake/TBB" "-DSHARPCT_TEST_FILTER=$engine_tests" >/dev/null
  cmake --build build-tsan -j "$jobs"
  TSAN_OPTIONS="halt_on_error=1:suppressions=$(pwd)/scripts/tsan.supp" \
    ctest --test-dir build-tsan --output-on-failure -j "$jobs" --timeout 1800 -R "$engine_names" -E "$slow"
fi
