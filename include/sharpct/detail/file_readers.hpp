/// @file detail/file_readers.hpp
/// @brief The two ways sharpct's own formats store samples, as VolumeReader implementations
///        shared by the NRRD, raw, VGI and MetaImage readers (defined in src/io/reader.cpp):
///        uncompressed at a byte offset of a file (read with pread, any box), or one gzip/zlib
///        stream (inflated forward, with a ring of the last kMaxBackPlanes planes).
///
/// Each format's open function parses its header, checks the file size, fills a VolumeInfo
/// and hands the data layout to one of these.
#pragma once

#include "sharpct/detail/zstream.hpp"
#include "sharpct/io/reader.hpp"

#include <cstdint>
#include <filesystem>
#include <memory>
#include <string>

namespace sharpct::detail {

/// Samples stored uncompressed, x fastest, the first at byte `dataStart` of `dataFile`.
/// readBox issues one pread per contiguous run (a whole-XY z-slab is one read; a box narrower
/// than the grid in x costs one read per row), swaps bytes for big-endian files and checks
/// float data for NaN/Inf. The caller has checked that the file is large enough.
std::unique_ptr<io::VolumeReader> makeRawFileReader(io::VolumeInfo info,
                                                    const std::filesystem::path& dataFile,
                                                    std::uint64_t dataStart, bool bigEndian);

/// Samples in one compressed stream that starts at byte `streamStart` of `dataFile`; the first
/// `skipBytes` decompressed bytes precede the data (NRRD byte skip). Planes are inflated in z
/// order; the last kMaxBackPlanes of them are kept, so a request may start up to that many
/// planes before the furthest plane read so far; further back is a FormatError ("...can only
/// be read forward"). A stream that ends early is reported when reached, naming the plane; the
/// end of the stream (checksum, surplus data) is checked when the last plane has been read.
/// Memory: min(nz, kMaxBackPlanes) planes of nx*ny samples.
std::unique_ptr<io::VolumeReader> makeInflatingReader(io::VolumeInfo info,
                                                      const std::filesystem::path& dataFile,
                                                      std::uint64_t streamStart,
                                                      std::uint64_t skipBytes, ZFormat format,
                                                      bool bigEndian);

/// Size of `file` in bytes; IoError naming it if that cannot be found out.
std::uint64_t fileSizeOf(const std::filesystem::path& file);

/// IoError "<file>: no such file" (or "is a directory") unless `file` is an existing file;
/// `context` (e.g. "data file named by x.vgi") is appended in parentheses when not empty.
void requireFile(const std::filesystem::path& file, const std::string& context = {});

/// Check that `file` holds exactly `dataBytes` bytes of data after `dataStart`: FormatError
/// "truncated: needs N bytes (...), file has M bytes", or "file has M bytes, <describer> N"
/// for a description that is wrong about the sizes, the type or the offset. `describer` names
/// where the sizes came from, verb included: "raw options describe", "header x.vgi describes".
void checkExactDataSize(const std::filesystem::path& file, std::uint64_t dataStart,
                        std::uint64_t dataBytes, const std::string& describer);

/// Report a non-fatal problem (dropped orientation, missing spacing): "warning: <msg>" on
/// stderr, each distinct message once per process (a run opens its input several times).
/// Messages about the spacing are dropped while a caller's spacing replaces the header's
/// (SpacingGiven).
void warn(const std::string& message);

/// For its lifetime on this thread, warn() drops messages about the spacing: io::openVolume
/// with a spacing given, which replaces whatever the header said or did not say.
class SpacingGiven {
public:
    explicit SpacingGiven(bool given);
    ~SpacingGiven();
    SpacingGiven(const SpacingGiven&) = delete;
    SpacingGiven& operator=(const SpacingGiven&) = delete;

private:
    bool mBefore;
};

/// Bytes of a volume of `dims` samples of `type`; FormatError naming `file` on overflow.
std::uint64_t volumeBytes(const std::filesystem::path& file, const Index3& dims, ScalarType type);

}  // namespace sharpct::detail
