/// @file io/reader.hpp
/// @brief Brick-level access to volumes on disk: one interface, one implementation per format.
///        A reader answers "give me the samples of this box" without reading the whole file.
///
/// The streaming engine asks for boxes in increasing z order (z-slabs, possibly overlapping
/// the previous request by a few planes), always from one thread at a time. Formats that can
/// only be read forward (gzip/zlib-compressed data) keep the last `kMaxBackPlanes` planes, so
/// that pattern costs nothing extra; a request further back restarts the stream from the top
/// (a second pass over the file, as the statistics pass makes).
#pragma once

#include "sharpct/grid.hpp"
#include "sharpct/volume.hpp"

#include <cstdint>
#include <filesystem>
#include <map>
#include <memory>
#include <optional>
#include <string>

namespace sharpct::io {

/// What a reader knows about its volume before reading samples.
struct VolumeInfo {
    GridGeometry geometry;
    ScalarType type = ScalarType::Float32;
    std::string sourcePath;                        ///< for messages and summaries
    std::string format;                            ///< "nrrd", "nrrd-gzip", "raw", "mha", "hdf5", "tiff", "vgi"
    std::optional<double> isovalueHint;            ///< header hint, if the format has one
    std::map<std::string, std::string> keyValues;  ///< header metadata kept for round trips
};

/// How far back a forward-only reader can go: the engine never asks for more.
constexpr Index kMaxBackPlanes = 16;

class VolumeReader {
public:
    virtual ~VolumeReader() = default;
    const VolumeInfo& info() const { return mInfo; }

    /// Copy the samples of `box` (inside the grid) into `out`: box.count() samples of
    /// info().type, x fastest, native byte order. Throws IoError / FormatError naming the file
    /// (truncated data, corrupt stream, NaN/Inf in float data: FormatError naming the voxel).
    virtual void readBox(const Box& box, void* out) = 0;

    /// Bytes read from storage so far (compressed bytes for compressed formats).
    std::uint64_t bytesRead() const { return mBytesRead; }

    /// Replace the spacing the file gave (or did not give: TIFF stacks) by the user's.
    void overrideSpacing(const Vec3d& spacingMm) { mInfo.geometry.spacingMm = spacingMm; }
    /// Replace the origin the file gave by the user's (world mm).
    void overrideOrigin(const Vec3d& originMm) { mInfo.geometry.originMm = originMm; }

    /// Stop checking float samples for NaN/Inf, for a pass over a file whose every sample an
    /// earlier pass has checked (the job's main pass after its statistics pass).
    void skipSampleCheck() { mCheckSamples = false; }

protected:
    /// checkFiniteSamples(box, data, mInfo.type, source) unless skipSampleCheck() was called.
    void checkSamples(const Box& box, const void* data, const std::string& source) const;

    VolumeInfo mInfo;
    std::uint64_t mBytesRead = 0;
    bool mCheckSamples = true;
};

/// Options for headerless raw input (`--raw-dims X,Y,Z --raw-type uint16 ...`).
struct RawOptions {
    Index3 dims{0, 0, 0};  ///< all zero: not a raw input
    ScalarType type = ScalarType::UInt16;
    Vec3d spacingMm{1.0, 1.0, 1.0};
    Vec3d originMm{0.0, 0.0, 0.0};
    std::uint64_t offsetBytes = 0;
    bool bigEndian = false;
    bool given() const { return dims.x > 0; }
};

/// Open a volume for brick-level reading, choosing the format from the path:
/// `.nrrd`/`.nhdr`, `.mhd`/`.mha`, `.h5`/`.hdf5` (optionally `file.h5:/path/to/dataset`),
/// `.vgi`, a folder or glob of `.tif`/`.tiff` slices, or any file when `raw.given()`.
/// Validates the header and the file size up front; throws IoError / FormatError.
/// `spacingMm` and `originMm`, when given, replace the header's before the geometry is
/// checked (every spacing finite, in kMinSpacingMm .. kMaxSpacingMm; the origin finite; the
/// directions a rotation: checkDirections); a given spacing also silences the readers'
/// warnings about a missing one.
std::unique_ptr<VolumeReader> openVolume(const std::string& spec, const RawOptions& raw = {},
                                         const std::optional<Vec3d>& spacingMm = {},
                                         const std::optional<Vec3d>& originMm = {});

/// The spacings a volume may have: a picometre to a thousand kilometres, so that the world
/// positions of any grid stay finite and distinct.
inline constexpr double kMinSpacingMm = 1e-9, kMaxSpacingMm = 1e9;

/// The geometry every volume must have, whatever its format: spacings in kMinSpacingMm ..
/// kMaxSpacingMm, a finite origin. Throws FormatError naming info.sourcePath.
void checkGeometry(const VolumeInfo& info);

/// Throws FormatError "<source>: <what> ..." unless geometry.directions are unit vectors
/// (within 1e-6) at right angles (|cos| <= 1e-4): a rotation, possibly with a flip. A sheared
/// or degenerate (non-invertible) matrix cannot be worked on in the grid-aligned frame.
/// `what` names the header field ("space directions", "TransformMatrix"). openVolume calls it
/// for every format.
void checkDirections(const GridGeometry& geometry, const std::string& source,
                     const std::string& what = "the axis directions");

/// Read a whole volume through a reader (the in-memory path).
Volume readWholeVolume(VolumeReader& reader);

}  // namespace sharpct::io
