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
  # Tests also use oneTBB and Eigen directly, which the library keeps private.
  target_link_libraries(${name} PRIVATE sharpct::sharpct TBB::tbb Eigen3::Eigen
                        GTest::gtest GTest::gmock GTest::gtest_main)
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

# The installed package: install into a temporary prefix and build a consumer against it.
if(SHARPCT_INSTALL)
  add_test(NAME install.ConsumerFindsThePackageAndFindsTheCubesCorners
           COMMAND ${CMAKE_COMMAND} -DBUILD_DIR=${PROJECT_BINARY_DIR} -DSOURCE_DIR=${PROJECT_SOURCE_DIR}
                   -DWORK_DIR=${CMAKE_CURRENT_BINARY_DIR}/install-test -DGENERATOR=${CMAKE_GENERATOR}
                   -P ${CMAKE_CURRENT_SOURCE_DIR}/install/install_test.cmake)
  set_tests_properties(install.ConsumerFindsThePackageAndFindsTheCubesCorners PROPERTIES
                       LABELS install TIMEOUT 300)
endif()
