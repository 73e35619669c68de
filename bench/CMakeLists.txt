# Micro-benchmarks per stage (Google Benchmark, Debian's libbenchmark-dev). Not run by ctest:
#   build/bench/stage_bench --benchmark_repetitions=5 --benchmark_report_aggregates_only=true
find_package(benchmark REQUIRED)
add_executable(stage_bench stage_bench.cpp)
target_link_libraries(stage_bench PRIVATE sharpct::sharpct benchmark::benchmark)
target_compile_options(stage_bench PRIVATE ${SHARPCT_WARNINGS})

# How much of the band the feature stage depends on (bench/README.md, "dependency cone"):
#   build/bench/band_census VOLUME ISOVALUE MIN_GRADIENT
add_executable(band_census band_census.cpp)
target_link_libraries(band_census PRIVATE sharpct::sharpct)
target_compile_options(band_census PRIVATE ${SHARPCT_WARNINGS})

# The analytic surface's distance and normal at points (bench/compare_flying_edges.py).
add_executable(surface_distance surface_distance.cpp)
# It reads the phantom parts of src/phantom_csg.hpp, which use Eigen.
target_link_libraries(surface_distance PRIVATE sharpct::sharpct Eigen3::Eigen)
target_compile_options(surface_distance PRIVATE ${SHARPCT_WARNINGS})

# gradients.h5's chunk codec against zlib, one thread (bench/README.md, "gradients.h5 chunked
# and compressed"):   build/bench/chunk_codec_bench GRADIENTS.h5 [PLANES=32] [REPEATS=5]
add_executable(chunk_codec_bench chunk_codec_bench.cpp)
target_link_libraries(chunk_codec_bench PRIVATE sharpct::sharpct ZLIB::ZLIB)
target_compile_options(chunk_codec_bench PRIVATE ${SHARPCT_WARNINGS})
