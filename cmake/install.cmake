# Install rules: the library `sharpct::sharpct`, its public headers and a relocatable CMake
# package (sharpctConfig.cmake, sharpctConfigVersion.cmake, sharpctTargets.cmake), as fmt and
# oneTBB install theirs; the tool and the Python module install beside them when built.
include(CMakePackageConfigHelpers)

set(SHARPCT_INSTALL_CMAKEDIR "${CMAKE_INSTALL_LIBDIR}/cmake/sharpct"
    CACHE STRING "Where sharpctConfig.cmake is installed (relative to the prefix)")

install(TARGETS sharpct_lib EXPORT sharpctTargets
        ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR}
        LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR}
        RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
# The public headers: everything under include/sharpct but detail/, of which only the two
# headers that public ones include (the assert macro, the page buffer of Volume and BoxArray).
install(DIRECTORY include/sharpct DESTINATION ${CMAKE_INSTALL_INCLUDEDIR}
        FILES_MATCHING PATTERN "*.hpp" PATTERN "detail" EXCLUDE)
install(FILES include/sharpct/detail/assert.hpp include/sharpct/detail/page_buffer.hpp
        DESTINATION ${CMAKE_INSTALL_INCLUDEDIR}/sharpct/detail)
install(EXPORT sharpctTargets NAMESPACE sharpct:: FILE sharpctTargets.cmake
        DESTINATION ${SHARPCT_INSTALL_CMAKEDIR})

get_target_property(SHARPCT_LIBRARY_TYPE sharpct_lib TYPE)
configure_package_config_file(cmake/sharpctConfig.cmake.in
  ${CMAKE_CURRENT_BINARY_DIR}/sharpctConfig.cmake
  INSTALL_DESTINATION ${SHARPCT_INSTALL_CMAKEDIR})
# 0.x: a minor version may change the API.
write_basic_package_version_file(${CMAKE_CURRENT_BINARY_DIR}/sharpctConfigVersion.cmake
  VERSION ${PROJECT_VERSION} COMPATIBILITY SameMinorVersion)
install(FILES ${CMAKE_CURRENT_BINARY_DIR}/sharpctConfig.cmake
              ${CMAKE_CURRENT_BINARY_DIR}/sharpctConfigVersion.cmake
        DESTINATION ${SHARPCT_INSTALL_CMAKEDIR})

if(TARGET sharpct)
  install(TARGETS sharpct RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
  if(TARGET sharpct-mpi)
    install(TARGETS sharpct-mpi RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
  endif()
endif()
