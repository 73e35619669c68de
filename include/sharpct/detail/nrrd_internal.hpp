/// @file detail/nrrd_internal.hpp
/// @brief Pieces of the NRRD reader/writer (src/io/nrrd.cpp) that the brick reader and the slab
///        writers reuse, so both paths locate the data and write headers the same way.
#pragma once

#include "sharpct/grid.hpp"
#include "sharpct/io/nrrd.hpp"
#include "sharpct/volume.hpp"

#include <cstdint>
#include <filesystem>
#include <istream>
#include <map>
#include <optional>
#include <string>

namespace sharpct::detail {

/// Skip `lines` newline-terminated lines at the current position of `in` (NRRD `line skip`);
/// returns the bytes skipped. FormatError naming `file` if it ends first.
std::uint64_t nrrdSkipLines(const std::filesystem::path& file, std::istream& in,
                            std::int64_t lines);

/// Where the raw data of `h` start, `pos` being the data file offset after the line skip;
/// checks that the file holds exactly the announced amount (at least that much for byte skip
/// -1): FormatError "truncated data: header says N bytes of data, file has M bytes", or
/// "header says N bytes of data, file has M bytes" for a header that lies about its sizes.
std::uint64_t nrrdRawDataStart(const io::NrrdHeader& h, std::uint64_t pos);

/// ValueError unless `key`/`value` can be written as a NRRD `key:=value` line.
void checkNrrdKeyValue(const std::string& key, const std::string& value);

/// What goes into a NRRD0004 header written by sharpct.
struct NrrdHeaderSpec {
    GridGeometry geometry;
    ScalarType type = ScalarType::Float32;
    int components = 1;                            ///< 1, or 3 (4-D vector layout)
    std::map<std::string, std::string> keyValues;  ///< checked with checkNrrdKeyValue first
    std::optional<double> isovalue;                ///< replaces keyValues["isovalue"]
    bool gzip = false;
    std::string dataFile;  ///< empty: attached header; else `data file:` (detached)
};

/// The header text, little-endian, ending with the blank line; values printed with %.17g.
std::string nrrdHeaderText(const NrrdHeaderSpec& spec);

}  // namespace sharpct::detail
