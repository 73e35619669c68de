/// @file detail/file_writers.hpp
/// @brief The one layout sharpct's own writers share (defined in src/io/writer.cpp): an
///        optional text header, then the samples little-endian, raw or deflated slab by slab,
///        and optionally a separate header file written at close() (NRRD `.nhdr` beside a raw
///        file, MetaImage `.mhd` beside its `.raw`).
#pragma once

#include "sharpct/io/reader.hpp"
#include "sharpct/io/writer.hpp"

#include <filesystem>
#include <memory>
#include <optional>
#include <string>

namespace sharpct::detail {

struct StreamWriterSpec {
    std::filesystem::path dataFile;     ///< created (truncated) at once
    std::string prefix;                 ///< written before the samples (an attached header)
    bool gzip = false;                  ///< gzip-deflate the samples (NRRD gzip encoding)
    std::filesystem::path headerFile;   ///< empty: none; else written by close()
    std::string headerText;             ///< what headerFile holds
};

/// A VolumeWriter for `info` (dims, type) with the layout of `spec`. writeSlab checks the z
/// order (ValueError), close() checks that every plane was written (ValueError) and reports
/// write errors (IoError naming the file).
std::unique_ptr<io::VolumeWriter> makeStreamWriter(const io::VolumeInfo& info,
                                                   StreamWriterSpec spec);

/// ValueError naming `path` unless `info` can be written: positive dims, positive finite
/// spacing, finite origin and isovalue hint.
void checkWritableInfo(const std::string& path, const io::VolumeInfo& info);

}  // namespace sharpct::detail
