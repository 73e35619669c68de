/// @file io/gradients_h5.hpp
/// @brief gradients.h5: the per-vertex gradient field and reliability flags of a run, written
///        box by box (so a streaming engine can write brick by brick), and a reader.
///
/// Layout (HDF5 1.10 file format, C order, so the last axis is the fastest):
/// - `/gradient`  float32, shape (nz, ny, nx, 3): gradient (gx, gy, gz) of vertex (i, j, k) at
///   [k][j][i][0..2]; units as the caller computed them (sharpct: value units per mm), in
///   world axes: writeBox turns the grid-frame gradients it is given by D
///   (GridGeometry::worldVector) when the grid is not axis-aligned.
/// - `/reliable`  uint8, shape (nz, ny, nx): 1 where the gradient is reliable, else 0.
/// - root attributes `dims` int64[3], `spacing` float64[3] (mm), `origin` float64[3] (mm),
///   all in x, y, z order; `directions` float64[9] (the world vectors of grid x, y, z) only
///   for a grid that is not axis-aligned.
/// - the same file is a VTKHDF ImageData file (VTK's vtkHDFReader, ParaView's "VTKHDF"
///   reader): group `/VTKHDF` with attributes `Version` int64[2] (1, 0), `Type` (the
///   9-character ASCII string "ImageData", scalar, fixed length), `WholeExtent` int64[6]
///   (0, nx-1, 0, ny-1, 0, nz-1), `Origin` and `Spacing` float64[3] (mm, as above) and
///   `Direction` float64[9] (VTK's direction matrix D row by row; D's column c is the world
///   vector of grid axis c, so this is `directions` transposed; the identity for a plain
///   grid); `/VTKHDF/PointData/gradient` and
///   `/VTKHDF/PointData/reliable` are hard links to `/gradient` and `/reliable` (the same
///   datasets, stored once). VTK 9.1's reader copies Direction into the image's direction
///   matrix but does not recompute the image's index-to-world transform (newer readers fill
///   the matrix the same way), so the points and bounds of the reader's own output, and of
///   filters fed by it, come out axis-aligned at Origin; a copy of the image
///   (vtkImageData::ShallowCopy) places a rotated grid where it is. The gradients are in
///   world axes either way. VTK 9.1's reader fails on a grid one vertex thick along y or z
///   (runs need at least 2 vertices per axis, so their files are read).
///
/// Storage (GradientCompression, `--gradients-compression`):
/// - none (the default, the fastest): both datasets chunked in 32^3-vertex chunks (and the
///   3 components), every chunk allocated when the file is created (so its place in the file
///   follows from the chunk alone, not from the order boxes arrive in) and never filled; boxes
///   go through HDF5's chunk cache (64 MiB a dataset) in any order. Vertices no box wrote read
///   back as zeros.
/// - deflate:L (zlib's level L, 1 ... 9): chunks of rows of one plane (about 32 Ki vertices:
///   whole rows where a row fits), compressed with HDF5's standard filters: shuffle then
///   deflate for `/gradient`, deflate for `/reliable`, which every HDF5 reader (h5py,
///   vtkHDFReader, ParaView) decodes. The writer compresses the chunks itself, on all threads
///   (HDF5's filter pipeline runs on one), each byte plane of a shuffled chunk as stored
///   blocks, Huffman-coded literals or zlib's LZ77, chosen from its bytes (io/chunk_codec.hpp:
///   the first two by sharpct's own deflate block writer), and stores them with
///   H5Dwrite_chunk, every chunk once and in chunk order: each is placed where the file ends
///   then. Whole planes that continue the planes stored so far are compressed and stored at
///   once; other boxes (columns, boxes out of plane order) wait in an unnamed scratch file
///   beside the output, 13 bytes a vertex, until close() stores the rest of the planes.
///   Vertices no box wrote read back as zeros. bench/README.md has what it saves and costs.
/// Either way, with object time stamps off, two files with the same content and storage are
/// byte for byte identical whatever boxes, in whatever order, wrote them (tested); zlib is the
/// only library that compresses, so builds with the same zlib write the same bytes. Memory:
/// memoryBytes(dims, compression).
///
/// Threads: call one writer from one thread at a time (a serial I/O node); which thread may
/// change between calls. The writer compresses in oneTBB tasks of the caller's arena (without
/// HDF5: HDF5 is called from the calling thread only). With a thread-safe HDF5 build (Debian's libhdf5 is one) HDF5 holds
/// a global lock, so HDF5 calls elsewhere in the process are safe but never run in parallel
/// with these; with a build that is not thread-safe no other thread may use HDF5 meanwhile.
/// These functions turn off HDF5's automatic error printing to stderr for the calling thread;
/// errors come back as exceptions that name the file and the dataset.
#pragma once

#include "sharpct/grid.hpp"

#include <cstdint>
#include <filesystem>
#include <memory>
#include <string>
#include <vector>

namespace sharpct::io {

/// How gradients.h5 stores its datasets (see above).
struct GradientCompression {
    /// The level `deflate` alone means: zlib's fastest.
    static constexpr int kDefaultDeflateLevel = 1;
    /// 0: none; 1 ... 9: shuffle + deflate at zlib's level.
    int deflateLevel = 0;
    bool operator==(const GradientCompression& o) const { return deflateLevel == o.deflateLevel; }
    bool operator!=(const GradientCompression& o) const { return !(*this == o); }
};

/// "none", "deflate" (level GradientCompression::kDefaultDeflateLevel) or "deflate:L" with
/// L in 1 ... 9. Throws ValueError naming the text and the choices otherwise.
GradientCompression parseGradientCompression(const std::string& text);
/// The text that parseGradientCompression reads back: "none" or "deflate:L".
std::string toString(const GradientCompression& compression);

class GradientH5Writer {
public:
    /// Creates (truncates) the file at path for a grid of geometry.dims vertices, stored as
    /// compression says, and writes the attributes. Throws ValueError for non-positive dims
    /// or a deflate level outside 0 ... 9, IoError if the file or a dataset cannot be created.
    GradientH5Writer(const std::filesystem::path& path, const GridGeometry& geometry,
                     const GradientCompression& compression = {});
    /// Closes the file if close() was not called, swallowing errors.
    ~GradientH5Writer();

    GradientH5Writer(GradientH5Writer&&) noexcept;
    GradientH5Writer& operator=(GradientH5Writer&&) noexcept;
    GradientH5Writer(const GradientH5Writer&) = delete;
    GradientH5Writer& operator=(const GradientH5Writer&) = delete;

    /// Writes the vertices of box (global vertex indices, half-open, inside dims):
    /// gradientXYZ holds box.count() * 3 floats, x fastest and the component fastest of all
    /// (gx, gy, gz of vertex lo, then of lo + (1,0,0), ...); reliable holds box.count() bytes
    /// in the same order. An empty box writes nothing. Boxes come in any order and boxes that
    /// overlap keep the last write; compressed, whole planes in plane order from plane 0 are
    /// stored at once (the fast path of a streaming run), anything else at close(), and a box
    /// may not reach below the planes stored already. Throws ValueError for a box outside the
    /// grid or (compressed) below the stored planes, IoError on a write failure or after
    /// close().
    void writeBox(const Box& box, const float* gradientXYZ, const std::uint8_t* reliable);
    /// As writeBox, for gradients already in world axes (read back from such a file).
    void writeBoxAsStored(const Box& box, const float* gradientXYZ, const std::uint8_t* reliable);
    /// Stores the planes not stored yet, flushes and closes the file. Throws IoError on
    /// failure. A second call does nothing.
    void close();

    const GridGeometry& geometry() const;

    /// The most memory a writer of a grid of dims holds beside the boxes its caller passes:
    /// HDF5's chunk caches (none), or the compression batches and each thread's chunk buffers
    /// (deflate).
    static std::uint64_t memoryBytes(const Index3& dims, const GradientCompression& compression);

private:
    void write(const Box& box, const float* gradientXYZ, const std::uint8_t* reliable, bool toWorld);
    struct Impl;
    std::unique_ptr<Impl> mImpl;
};

/// Contents of a gradients.h5 file.
struct GradientH5Contents {
    GridGeometry geom;
    std::vector<float> gradient;         ///< vertexCount() * 3, x fastest, component fastest
    std::vector<std::uint8_t> reliable;  ///< vertexCount(), x fastest
};

/// Reads a gradients.h5 a slab of planes at a time (a merge of shards' parts holds one slab,
/// not the file). Opening checks what readGradientH5 checks.
class GradientH5Reader {
public:
    /// Throws as readGradientH5 does.
    explicit GradientH5Reader(const std::filesystem::path& path);
    ~GradientH5Reader();
    GradientH5Reader(const GradientH5Reader&) = delete;
    GradientH5Reader& operator=(const GradientH5Reader&) = delete;

    const GridGeometry& geometry() const;
    /// Planes [z0, z1) (inside dims) as stored: (z1 - z0) * ny * nx * 3 floats and as many
    /// marks / 3, x fastest. Throws IoError naming the file on a read failure.
    void readPlanes(Index z0, Index z1, float* gradientXYZ, std::uint8_t* reliable);

private:
    struct Impl;
    std::unique_ptr<Impl> mImpl;
};

/// Reads a whole gradients.h5 into memory (13 bytes per vertex). Throws IoError if the file
/// does not exist or cannot be read, FormatError (naming the file and the dataset or
/// attribute) if it is not HDF5, lacks a dataset or attribute, or a shape does not match
/// `dims`.
GradientH5Contents readGradientH5(const std::filesystem::path& path);

}  // namespace sharpct::io
