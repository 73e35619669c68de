# ctest (label install): install the build into a temporary prefix, then configure, build and
# run tests/install/consumer against it with find_package(sharpct CONFIG REQUIRED).
# With PYTHON (an interpreter) and PYTHON_DIR (the module's folder under the prefix), the
# installed module is imported and run too.
# cmake -DBUILD_DIR=... -DSOURCE_DIR=... -DWORK_DIR=... -DGENERATOR=... -P install_test.cmake
file(REMOVE_RECURSE "${WORK_DIR}")
set(prefix "${WORK_DIR}/prefix")
function(run)
  execute_process(COMMAND ${ARGN} RESULT_VARIABLE rc)
  if(NOT rc EQUAL 0)
    string(REPLACE ";" " " line "${ARGN}")
    message(FATAL_ERROR "failed (${rc}): ${line}")
  endif()
endfunction()
run(${CMAKE_COMMAND} --install "${BUILD_DIR}" --prefix "${prefix}")
if(EXISTS "${prefix}/include/sharpct/detail/zstream.hpp")
  message(FATAL_ERROR "an internal header (detail/zstream.hpp) was installed")
endif()
# A sanitized library needs its sanitizer in whatever links it (SANITIZE: SHARPCT_SANITIZE).
set(flags "")
if(SANITIZE)
  set(flags "-DCMAKE_CXX_FLAGS=-fsanitize=${SANITIZE}" "-DCMAKE_EXE_LINKER_FLAGS=-fsanitize=${SANITIZE}")
endif()
run(${CMAKE_COMMAND} -S "${SOURCE_DIR}/tests/install/consumer" -B "${WORK_DIR}/build"
    -G "${GENERATOR}" -DCMAKE_BUILD_TYPE=Release "-DCMAKE_PREFIX_PATH=${prefix}" ${flags})
run(${CMAKE_COMMAND} --build "${WORK_DIR}/build")
run("${WORK_DIR}/build/consumer")
if(PYTHON)
  # (no semicolons: run() passes its arguments on as a list)
  run("${PYTHON}" -c "import sys
sys.path.insert(0, '${prefix}/${PYTHON_DIR}')
import numpy as np, sharpct
assert sharpct.__file__.startswith('${prefix}'), sharpct.__file__
z, y, x = np.mgrid[0:41, 0:41, 0:41]
f = np.maximum.reduce([abs(x - 20.3), abs(y - 19.7), abs(z - 20.1)]).astype(np.float32)
r = sharpct.find_features(f, isovalue=10.4)
assert (r.features['type'] == 3).sum() == 8, r.features
print('installed module: 8 corners')")
endif()
