cmake_minimum_required(VERSION 3.25)
project(sharpct VERSION 0.1.0 LANGUAGES C CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)

if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()
message(STATUS "sharpct: build type ${CMAKE_BUILD_TYPE}")

option(SHARPCT_WERROR "Treat warnings as errors" OFF)
# Tests, benchmarks, fuzz targets and the tool are on by default only when sharpct is the
# project being built, not a subproject of another (add_subdirectory, FetchContent).
option(SHARPCT_BUILD_TESTS "Build the tests" ${PROJECT_IS_TOP_LEVEL})
option(SHARPCT_INSTALL "Generate the install target (library, headers, CMake package)" ${PROJECT_IS_TOP_LEVEL})
option(SHARPCT_ASSERTS "Enable internal invariant checks (SHARPCT_ASSERT)" OFF)
set(SHARPCT_SANITIZE "" CACHE STRING "Sanitizer: address|thread|undefined (empty: none)")

find_package(TBB REQUIRED)
find_package(Eigen3 3.3 REQUIRED NO_MODULE)
find_package(HDF5 REQUIRED COMPONENTS C)
find_package(Boost REQUIRED COMPONENTS program_options)
find_package(ZLIB REQUIRED)
find_package(TIFF REQUIRED)
find_package(nlohmann_json 3 REQUIRED)
find_package(Threads REQUIRED)

set(SHARPCT_WARNINGS -Wall -Wextra -Wpedantic -Wshadow -Wconversion -Wno-sign-conversion)
if(SHARPCT_WERROR)
  list(APPEND SHARPCT_WARNINGS -Werror)
endif()
# scripts/fuzz.sh builds with libFuzzer: every object then carries its coverage counters, so
# that the fuzzer sees the parsers' branches, not only the targets'.
set(SHARPCT_FUZZ_ENGINE "standalone" CACHE STRING "standalone (replay corpora) or libfuzzer (clang)")
if(SHARPCT_FUZZ_ENGINE STREQUAL "libfuzzer")
  add_compile_options(-fsanitize=fuzzer-no-link)
endif()
if(SHARPCT_SANITIZE)
  add_compile_options(-fsanitize=${SHARPCT_SANITIZE} -fno-omit-frame-pointer)
  add_link_options(-fsanitize=${SHARPCT_SANITIZE})
endif()

# The library: every source under src/ except the command-line tool.
file(GLOB_RECURSE SHARPCT_LIB_SOURCES CONFIGURE_DEPENDS src/*.cpp)
list(FILTER SHARPCT_LIB_SOURCES EXCLUDE REGEX "/src/cli/")
# Developer aid: build only the sources whose path matches this regex (parallel work on parts).
set(SHARPCT_SOURCE_FILTER "" CACHE STRING "Regex: build only matching library sources and tests")
if(SHARPCT_SOURCE_FILTER)
  list(FILTER SHARPCT_LIB_SOURCES INCLUDE REGEX "${SHARPCT_SOURCE_FILTER}")
endif()
add_library(sharpct_lib ${SHARPCT_LIB_SOURCES})
add_library(sharpct::sharpct ALIAS sharpct_lib)
set_target_properties(sharpct_lib PROPERTIES OUTPUT_NAME sharpct)
set_target_properties(sharpct_lib PROPERTIES EXPORT_NAME sharpct)
include(GNUInstallDirs)
target_include_directories(sharpct_lib PUBLIC
  $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>
  $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
target_include_directories(sharpct_lib SYSTEM PRIVATE ${HDF5_INCLUDE_DIRS})
# Public headers include nlohmann/json (job, phantom, score) and nothing else of the
# dependencies; Eigen is header-only and used in src/ alone, so it is not exported at all.
target_link_libraries(sharpct_lib
  PUBLIC nlohmann_json::nlohmann_json
  PRIVATE TBB::tbb Threads::Threads $<BUILD_INTERFACE:Eigen3::Eigen> ${HDF5_C_LIBRARIES}
          ZLIB::ZLIB TIFF::TIFF)
target_compile_options(sharpct_lib PRIVATE ${SHARPCT_WARNINGS})
set_source_files_properties(src/version.cpp PROPERTIES COMPILE_DEFINITIONS SHARPCT_VERSION="${PROJECT_VERSION}")
# The normals kernel's square root vectorises only without errno (its argument is never
# negative, so nothing else changes).
set_source_files_properties(src/gradient.cpp PROPERTIES COMPILE_OPTIONS -fno-math-errno)
if(SHARPCT_ASSERTS)
  target_compile_definitions(sharpct_lib PUBLIC SHARPCT_ENABLE_ASSERTS=1)
endif()

# The command-line tool: a thin layer over the library.
option(SHARPCT_BUILD_CLI "Build the sharpct command-line tool" ${PROJECT_IS_TOP_LEVEL})
if(SHARPCT_BUILD_CLI)
  # Its option parsing (INI configs, triples, raw options) is a library of its own, which the
  # fuzz targets call too.
  add_library(sharpct_cli_options STATIC src/cli/options.cpp)
  target_link_libraries(sharpct_cli_options PUBLIC sharpct::sharpct Boost::program_options)
  target_compile_options(sharpct_cli_options PRIVATE ${SHARPCT_WARNINGS})
  file(GLOB SHARPCT_CLI_SOURCES CONFIGURE_DEPENDS src/cli/*.cpp)
  list(REMOVE_ITEM SHARPCT_CLI_SOURCES ${CMAKE_CURRENT_SOURCE_DIR}/src/cli/options.cpp)
  add_executable(sharpct ${SHARPCT_CLI_SOURCES})
  target_link_libraries(sharpct PRIVATE sharpct_cli_options)
  # MPI ranks (`mpirun -np N sharpct run`, src/cli/mpi.hpp) where OpenMPI is installed: the
  # same tool linked with MPI as sharpct-mpi, which sharpct becomes (exec) when a launcher
  # starts it as one of several ranks, so that a plain run loads no MPI library. The library
  # never needs MPI.
  find_package(MPI COMPONENTS CXX QUIET)
  option(SHARPCT_MPI "Build sharpct-mpi, the tool with MPI ranks (needs an MPI, e.g. libopenmpi-dev)" ${MPI_CXX_FOUND})
  if(SHARPCT_MPI)
    if(NOT MPI_CXX_FOUND)
      message(FATAL_ERROR "SHARPCT_MPI is on but no MPI was found (apt install libopenmpi-dev)")
    endif()
    add_executable(sharpct-mpi ${SHARPCT_CLI_SOURCES})
    target_link_libraries(sharpct-mpi PRIVATE sharpct_cli_options MPI::MPI_CXX)
    target_compile_options(sharpct-mpi PRIVATE ${SHARPCT_WARNINGS})
    target_compile_definitions(sharpct-mpi PRIVATE SHARPCT_HAVE_MPI=1)
    add_dependencies(sharpct sharpct-mpi)
  endif()
  target_compile_options(sharpct PRIVATE ${SHARPCT_WARNINGS})
endif()

# The Python module (python/): on by default where pybind11 and the Python headers are found,
# for the top-level project. It takes the tool's option parsing too, so both libraries are
# built position-independent for it. The interpreter defaults to Debian's, which has numpy.
if(NOT DEFINED Python_EXECUTABLE AND EXISTS /usr/bin/python3)
  set(Python_EXECUTABLE /usr/bin/python3 CACHE FILEPATH "Python interpreter of the module and its tests")
endif()
set(PYBIND11_FINDPYTHON ON)
find_package(pybind11 CONFIG QUIET)
set(SHARPCT_PYTHON_DEFAULT OFF)
# (Not in sanitized or fuzzing builds: python3 cannot load a module built with a sanitizer's
# runtime unless that runtime is preloaded.)
if(pybind11_FOUND AND PROJECT_IS_TOP_LEVEL AND SHARPCT_BUILD_CLI AND NOT SHARPCT_SANITIZE
   AND SHARPCT_FUZZ_ENGINE STREQUAL "standalone")
  set(SHARPCT_PYTHON_DEFAULT ON)
endif()
option(SHARPCT_BUILD_PYTHON "Build the Python module (pybind11)" ${SHARPCT_PYTHON_DEFAULT})
if(SHARPCT_BUILD_PYTHON)
  if(NOT pybind11_FOUND OR NOT SHARPCT_BUILD_CLI)
    message(FATAL_ERROR "SHARPCT_BUILD_PYTHON needs pybind11 (Debian: pybind11-dev) and SHARPCT_BUILD_CLI")
  endif()
  set_target_properties(sharpct_lib sharpct_cli_options PROPERTIES POSITION_INDEPENDENT_CODE ON)
  add_subdirectory(python)
endif()

# The authors' small test volumes live beside the repository in shared/.
set(SHARPCT_TESTDATA_DIR "${CMAKE_CURRENT_SOURCE_DIR}/../shared/data/sharpiso-testdata"
    CACHE PATH "Folder of the sharpiso test volumes")

if(SHARPCT_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()

# Fuzz targets of every header parser (fuzz/): replayed over their corpora by ctest, fuzzed
# with libFuzzer by scripts/fuzz.sh (SHARPCT_FUZZ_ENGINE=libfuzzer, clang).
option(SHARPCT_BUILD_FUZZ "Build the fuzz targets (fuzz/)" ${PROJECT_IS_TOP_LEVEL})
if(SHARPCT_BUILD_FUZZ AND SHARPCT_BUILD_CLI)
  add_subdirectory(fuzz)
endif()

option(SHARPCT_BUILD_BENCH "Build the micro-benchmarks (bench/)" ${PROJECT_IS_TOP_LEVEL})
if(SHARPCT_BUILD_BENCH)
  add_subdirectory(bench)
endif()

# Installation: the library with its public headers and a CMake package, so that a project
# can `find_package(sharpct CONFIG REQUIRED)` and link `sharpct::sharpct` (cmake/install.cmake).
if(SHARPCT_INSTALL)
  include(cmake/install.cmake)
endif()
