/// @file version.hpp
/// @brief The library's version (CMake's project version), as `sharpct --version` and every
///        summary.json report it.
#pragma once

namespace sharpct {

/// "MAJOR.MINOR.PATCH".
const char* version();

}  // namespace sharpct
