# Micro-benchmarks per stage (Google Benchmark, Debian's libbenchmark-dev). Not run by ctest:
#   build/bench/stage_bench --benchmark_repetitions=5 --benchmark_report_aggregates_only=true
find_package(benchmark REQUIRED)
add_executable(stage_bench stage_bench.cpp)
target_link_libraries(stage_bench PRIVATE sharpct::sharpct benchmark::benchmark)
target_compile_options(stage_bench PRIVATE ${SHARPCT_WARNINGS})
