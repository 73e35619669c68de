/// @file io/writer.hpp
/// @brief Slab-by-slab volume writers (NRRD, raw, MetaImage, HDF5, TIFF stacks), so huge
///        volumes can be generated or converted without holding them in memory, and
///        `convertVolume` built on the readers of reader.hpp.
#pragma once

#include "sharpct/interrupt.hpp"
#include "sharpct/io/reader.hpp"

#include <filesystem>
#include <functional>
#include <memory>
#include <optional>
#include <string>

namespace sharpct::io {

enum class VolumeFormat { Nrrd, NrrdGzip, Raw, MetaImage, Hdf5, Tiff };

/// Format from an output path: .nrrd (raw encoding; gzip only by name), .raw, .mha/.mhd,
/// .h5/.hdf5, .tif/.tiff (a stack of slices, see the TIFF writer). Throws ValueError otherwise.
VolumeFormat formatFromPath(const std::string& path);
/// "nrrd", "nrrd-gzip", "raw", "mha", "hdf5", "tiff"; throws ValueError otherwise.
VolumeFormat formatFromName(const std::string& name);

/// Writes z-planes in increasing order. The file is complete only after close(); a writer
/// destroyed without close() leaves a partial file that the caller removes (callers write to a
/// temporary name and rename it when close() returned).
class VolumeWriter {
public:
    virtual ~VolumeWriter() = default;
    /// Planes [z0, z1) of the volume: (z1-z0)*nx*ny samples of info.type, x fastest. z0 must be
    /// the end of the previous slab (0 at first).
    virtual void writeSlab(Index z0, Index z1, const void* data) = 0;
    virtual void close() = 0;
};

/// Create a writer for a volume described by `info` (geometry, type, isovalue hint, keys).
std::unique_ptr<VolumeWriter> createVolumeWriter(const std::string& path, const VolumeInfo& info,
                                                 VolumeFormat format);

/// Convert between formats: writeVolume with the input's samples. Geometry (spacing, origin,
/// directions) and the isovalue hint go with the samples; `spacingMm` / `originMm` replace the
/// input's (as openVolume). `interrupter`: as writeVolume's.
void convertVolume(const std::string& input, const std::string& output, VolumeFormat format,
                   const RawOptions& raw = {}, const std::optional<Vec3d>& spacingMm = {},
                   const std::optional<Vec3d>& originMm = {}, Interrupter* interrupter = nullptr);

/// Fills planes [z0, z1) of the volume into `out` ((z1-z0)*nx*ny samples of the volume's type).
using SlabSource = std::function<void(Index z0, Index z1, void* out)>;

/// Writes the volume that `fill` makes, slab by slab (bounded memory), as `output` in `format`:
/// into a temporary folder beside it, every file moved into place only once all are complete
/// (the volume's own file last), so a failure or a stop leaves nothing under a final name.
/// `interrupter` is asked before every slab and before the moves: Cancelled, nothing written.
/// `sidecars`, if given, writes further files (under their final names) into the temporary
/// folder it is passed once the volume is complete; they are moved into place with it, before
/// it. Throws IoError naming `output` for a missing folder or a write error.
using SidecarWriter = std::function<void(const std::filesystem::path& folder)>;
void writeVolume(const std::string& output, const VolumeInfo& info, VolumeFormat format,
                 const SlabSource& fill, Interrupter* interrupter = nullptr,
                 const SidecarWriter& sidecars = {});

}  // namespace sharpct::io
