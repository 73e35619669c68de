# One executable per parser. By default each is linked with standalone_main.cpp and replays
# its corpus as a test (label "fuzz"): every seed, and every input a fuzzing run added, stays a
# regression test. With SHARPCT_FUZZ_ENGINE=libfuzzer (clang) they link libFuzzer instead, for
# scripts/fuzz.sh.
set(SHARPCT_FUZZ_TARGETS nrrd metaimage vgi hdf5 tiff raw_options config)
foreach(name IN LISTS SHARPCT_FUZZ_TARGETS)
  if(SHARPCT_FUZZ_ENGINE STREQUAL "libfuzzer")
    add_executable(fuzz_${name} fuzz_${name}.cpp)
    target_compile_options(fuzz_${name} PRIVATE -fsanitize=fuzzer)
    target_link_options(fuzz_${name} PRIVATE -fsanitize=fuzzer)
  else()
    add_executable(fuzz_${name} fuzz_${name}.cpp standalone_main.cpp)
  endif()
  target_link_libraries(fuzz_${name} PRIVATE sharpct_cli_options)
  target_compile_options(fuzz_${name} PRIVATE ${SHARPCT_WARNINGS})
  if(SHARPCT_BUILD_TESTS AND SHARPCT_FUZZ_ENGINE STREQUAL "standalone")
    add_test(NAME fuzz.${name}.corpus
             COMMAND fuzz_${name} ${CMAKE_CURRENT_SOURCE_DIR}/corpus/${name})
    set_tests_properties(fuzz.${name}.corpus PROPERTIES LABELS fuzz TIMEOUT 300
                         ENVIRONMENT "TMPDIR=${CMAKE_CURRENT_BINARY_DIR}")
  endif()
endforeach()
