find_package(GTest REQUIRED)
include(GoogleTest)

# Tests hold to the library's warnings except -Wconversion (test arithmetic mixes index and
# floating types freely, on purpose).
set(SHARPCT_TEST_WARNINGS ${SHARPCT_WARNINGS})
list(REMOVE_ITEM SHARPCT_TEST_WARNINGS -Wconversion -Wno-sign-conversion)
list(APPEND SHARPCT_TEST_WARNINGS -Wno-dangling-else)  # gtest macros in unbraced ifs

# One gtest executable per test file; tests/ mirrors include/sharpct/.
file(GLOB_RECURSE SHARPCT_TEST_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*_test.cpp)
if(SHARPCT_SOURCE_FILTER)
  list(FILTER SHARPCT_TEST_SOURCES INCLUDE REGEX "${SHARPCT_SOURCE_FILTER}")
endif()
foreach(src IN LISTS SHARPCT_TEST_SOURCES)
  get_filename_component(name ${src} NAME_WE)
  add_executable(${name} ${src})
  target_link_libraries(${name} PRIVATE sharpct::sharpct GTest::gtest GTest::gmock GTest::gtest_main)
  target_include_directories(${name} PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
  target_compile_options(${name} PRIVATE ${SHARPCT_TEST_WARNINGS})
  target_compile_definitions(${name} PRIVATE
    SHARPCT_TESTDATA_DIR="${SHARPCT_TESTDATA_DIR}"
    SHARPCT_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
  if(SHARPCT_SANITIZE)
    target_compile_definitions(${name} PRIVATE SHARPCT_SANITIZED=1)
  endif()
  if(TARGET sharpct)
    target_compile_definitions(${name} PRIVATE SHARPCT_CLI="$<TARGET_FILE:sharpct>")
    add_dependencies(${name} sharpct)
  endif()
  gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 600)
endforeach()

# Bounded memory: stream a volume 4x larger than --memory-limit (label "memory"; CI runs it).
if(TARGET sharpct)
  add_test(NAME memory.StreamingStaysUnderTheLimit
           COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/memory/streaming_memory.sh $<TARGET_FILE:sharpct>)
  set_tests_properties(memory.StreamingStaysUnderTheLimit PROPERTIES LABELS memory TIMEOUT 900)
endif()

# The VTP outputs read back with VTK's own Python reader (python3-vtk9); skipped, with the
# reason printed, where `import vtk` fails.
add_test(NAME python.VtpFilesReadWithVtk
         COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/python/vtp_check.py $<TARGET_FILE:sharpct>
                 ${CMAKE_CURRENT_BINARY_DIR}/vtp_check)
set_tests_properties(python.VtpFilesReadWithVtk PROPERTIES SKIP_RETURN_CODE 77 TIMEOUT 120)
