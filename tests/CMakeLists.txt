find_package(GTest REQUIRED)
include(GoogleTest)

# Tests hold to the library's warnings except -Wconversion (test arithmetic mixes index and
# floating types freely, on purpose).
set(SHARPCT_TEST_WARNINGS ${SHARPCT_WARNINGS})
list(REMOVE_ITEM SHARPCT_TEST_WARNINGS -Wconversion -Wno-sign-conversion)
list(APPEND SHARPCT_TEST_WARNINGS -Wno-dangling-else)  # gtest macros in unbraced ifs

# One gtest executable per test file; tests/ mirrors include/sharpct/.
file(GLOB_RECURSE SHARPCT_TEST_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*_test.cpp)
foreach(filter IN ITEMS "${SHARPCT_SOURCE_FILTER}" "${SHARPCT_TEST_FILTER}")
  if(filter)
    list(FILTER SHARPCT_TEST_SOURCES INCLUDE REGEX "${filter}")
  endif()
endforeach()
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
  if(name STREQUAL "mpi_test")
    if(SHARPCT_MPI)
      target_compile_definitions(${name} PRIVATE SHARPCT_CLI_MPI=1)
      add_dependencies(${name} sharpct-mpi)
    endif()
    gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 600 LABELS mpi)
  else()
    gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 600)
  endif()
endforeach()

# The deflate writer's tests decode with zlib's own uncompress.
if(TARGET deflate_writer_test)
  target_link_libraries(deflate_writer_test PRIVATE ZLIB::ZLIB)
endif()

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
                   "-DPYTHON=$<$<TARGET_EXISTS:sharpct_python>:${Python_EXECUTABLE}>"
                   -DPYTHON_DIR=${SHARPCT_INSTALL_PYTHONDIR} "-DSANITIZE=${SHARPCT_SANITIZE}"
                   -P ${CMAKE_CURRENT_SOURCE_DIR}/install/install_test.cmake)
  set_tests_properties(install.ConsumerFindsThePackageAndFindsTheCubesCorners PROPERTIES
                       LABELS install TIMEOUT 300)
endif()

# The Python module's tests (pytest), against the module in the build tree and the tool.
if(TARGET sharpct_python AND TARGET sharpct)
  execute_process(COMMAND ${Python_EXECUTABLE} -c "import numpy, pytest" RESULT_VARIABLE SHARPCT_PYTEST_MISSING
                  OUTPUT_QUIET ERROR_QUIET)
  if(SHARPCT_PYTEST_MISSING)
    message(WARNING "sharpct: ${Python_EXECUTABLE} lacks numpy or pytest (python3-numpy, python3-pytest): "
                    "the Python module is built but not tested")
  endif()
endif()
if(TARGET sharpct_python AND TARGET sharpct AND NOT SHARPCT_PYTEST_MISSING)
  add_test(NAME python.pytest
           COMMAND ${Python_EXECUTABLE} -m pytest -q -p no:cacheprovider ${CMAKE_CURRENT_SOURCE_DIR}/python)
  set_tests_properties(python.pytest PROPERTIES LABELS python TIMEOUT 600
    ENVIRONMENT "PYTHONPATH=${PROJECT_BINARY_DIR}/python;SHARPCT_CLI=$<TARGET_FILE:sharpct>")
endif()

# The VTP outputs read back with VTK's own Python reader (python3-vtk9); skipped, with the
# reason printed, where `import vtk` fails.
if(TARGET sharpct)
  add_test(NAME python.VtpFilesReadWithVtk
           COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/python/vtp_check.py $<TARGET_FILE:sharpct>
                   ${CMAKE_CURRENT_BINARY_DIR}/vtp_check)
  set_tests_properties(python.VtpFilesReadWithVtk PROPERTIES SKIP_RETURN_CODE 77 TIMEOUT 120)
  # The preview PNG of scripts/plot_features.py; skipped, saying why, without matplotlib.
  add_test(NAME python.PreviewPng
           COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/python/preview_check.py $<TARGET_FILE:sharpct>
                   ${CMAKE_CURRENT_BINARY_DIR}/preview_check)
  set_tests_properties(python.PreviewPng PROPERTIES SKIP_RETURN_CODE 77 TIMEOUT 120)
endif()

# gradients_h5_test reads the files' layout with the HDF5 C API, apart from the library's
# reader (which keeps HDF5 private).
if(TARGET gradients_h5_test)
  target_include_directories(gradients_h5_test SYSTEM PRIVATE ${HDF5_INCLUDE_DIRS})
  target_link_libraries(gradients_h5_test PRIVATE ${HDF5_C_LIBRARIES})
endif()
