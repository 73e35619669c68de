# The Python module `sharpct` (pybind11), importable from ${CMAKE_BINARY_DIR}/python and, once
# installed, from ${SHARPCT_INSTALL_PYTHONDIR} under the prefix.
pybind11_add_module(sharpct_python MODULE sharpct_module.cpp)
set_target_properties(sharpct_python PROPERTIES OUTPUT_NAME sharpct
                      LIBRARY_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/python)
target_link_libraries(sharpct_python PRIVATE sharpct::sharpct sharpct_cli_options)
target_compile_options(sharpct_python PRIVATE ${SHARPCT_WARNINGS})

set(SHARPCT_INSTALL_PYTHONDIR "${CMAKE_INSTALL_LIBDIR}/python3/dist-packages"
    CACHE STRING "Where the Python module is installed (relative to the prefix)")
if(SHARPCT_INSTALL)
  install(TARGETS sharpct_python LIBRARY DESTINATION ${SHARPCT_INSTALL_PYTHONDIR})
endif()
