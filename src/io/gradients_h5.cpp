#include "sharpct/io/gradients_h5.hpp"
#include "sharpct/io/output_set.hpp"

#include "sharpct/error.hpp"

#include "box_spill.hpp"
#include "chunk_codec.hpp"
#include "hdf5_util.hpp"

#include <hdf5.h>

#include <oneapi/tbb/enumerable_thread_specific.h>
#include <oneapi/tbb/parallel_for.h>
#include <oneapi/tbb/task_arena.h>

#include <algorithm>
#include <array>
#include <cstring>
#include <string>
#include <system_error>
#include <utility>

namespace sharpct::io {

namespace fs = std::filesystem;

namespace {

constexpr const char* kGradient = "/gradient";
constexpr const char* kReliable = "/reliable";
constexpr const char* kVtkGroup = "/VTKHDF";
constexpr const char* kVtkPointData = "/VTKHDF/PointData";
constexpr const char* kVtkGradient = "/VTKHDF/PointData/gradient";
constexpr const char* kVtkReliable = "/VTKHDF/PointData/reliable";
// Uncompressed: cubic chunks of this edge, and a chunk cache per dataset that holds a few
// hundred gradient chunks (384 KiB each), so bricks that straddle chunk boundaries usually
// complete a chunk before it is evicted. w0 = 1 evicts fully written chunks first.
constexpr hsize_t kChunkEdge = 32;
constexpr std::size_t kChunkCacheBytes = std::size_t{64} << 20;
constexpr std::size_t kChunkCacheSlots = 12421;  // prime, well above the chunks that fit
// Compressed: a chunk is rows of one plane, about this many vertices (384 KiB of gradients, under the
// 1 MiB chunk cache a reader has by default, and enough for zlib's 32 KiB window).
constexpr Index kChunkVertices = Index{1} << 15;
// Chunks are compressed in batches of whole chunk rows of about this many vertices (2 MiB
// vertices: 26 MiB raw, enough chunks for every thread), then stored in order.
constexpr Index kBatchVertices = Index{1} << 21;

using detail::Handle;
using detail::hdf5Detail;
using detail::silenceHdf5;

[[noreturn]] void ioFail(const fs::path& file, const std::string& what) {
    throw IoError("gradients file '" + publicPath(file).string() + "': " + what + hdf5Detail());
}
[[noreturn]] void formatFail(const fs::path& file, const std::string& what) {
    throw FormatError("gradients file '" + file.string() + "': " + what + hdf5Detail());
}

Handle check(hid_t id, Handle::Closer closer, const fs::path& file, const std::string& what) {
    if (id < 0) ioFail(file, what);
    return Handle(id, closer);
}

// A one-dimensional attribute of n numbers on loc (the file's root group or another group).
void writeAttribute(hid_t loc, const fs::path& path, const char* name, hid_t fileType,
                    hid_t memType, const void* data, hsize_t n = 3) {
    Handle space = check(H5Screate_simple(1, &n, nullptr), H5Sclose, path,
                         std::string("cannot create attribute '") + name + "'");
    Handle attr = check(H5Acreate2(loc, name, fileType, space.get(), H5P_DEFAULT, H5P_DEFAULT),
                        H5Aclose, path, std::string("cannot create attribute '") + name + "'");
    if (H5Awrite(attr.get(), memType, data) < 0)
        ioFail(path, std::string("cannot write attribute '") + name + "'");
}

// The chunk layout of a grid: a chunk is rows [ty * rows, +rows) x columns [tx * cols, +cols)
// of one plane, at most kChunkVertices, with the whole row when it fits. A chunk row (z, ty)
// is the chunks of rows [ty * rows, +rows) of plane z; chunk rows in order are consecutive
// vertices of the grid (x fastest).
struct ChunkLayout {
    Index3 dims;
    Index cols, rows, tilesX, tilesY;

    explicit ChunkLayout(const Index3& d)
        : dims(d),
          cols(std::min(d.x, kChunkVertices)),
          rows(std::clamp(kChunkVertices / cols, Index{1}, d.y)),
          tilesX((d.x + cols - 1) / cols),
          tilesY((d.y + rows - 1) / rows) {}
    Index chunkVertices() const { return cols * rows; }
    Index chunkRows() const { return dims.z * tilesY; }
    /// The linear index of the first vertex of chunk row q (q == chunkRows(): the end).
    Index firstVertex(Index q) const {
        return (q / tilesY) * dims.x * dims.y + (q % tilesY) * rows * dims.x;
    }
    /// Chunk rows of a batch: about kBatchVertices, at least one.
    Index batchRows() const { return std::max<Index>(1, kBatchVertices / (rows * dims.x)); }
};

// Uncompressed: cubic chunks, all allocated at creation, written through the chunk cache.
// Early allocation fixes every chunk's file address at creation, in chunk order, so the file
// does not depend on the order boxes arrive in; with no fill written, creation costs no I/O
// and untouched chunks read back as the zeros of a fresh file.
bool setPlainLayout(hid_t dcpl, hid_t dapl, const std::vector<hsize_t>& shape) {
    std::vector<hsize_t> chunk(shape.size());
    for (std::size_t d = 0; d < shape.size(); ++d) chunk[d] = std::min(shape[d], kChunkEdge);
    return H5Pset_chunk(dcpl, static_cast<int>(shape.size()), chunk.data()) >= 0 &&
           H5Pset_alloc_time(dcpl, H5D_ALLOC_TIME_EARLY) >= 0 &&
           H5Pset_fill_time(dcpl, H5D_FILL_TIME_NEVER) >= 0 &&
           H5Pset_chunk_cache(dapl, kChunkCacheSlots, kChunkCacheBytes, 1.0) >= 0;
}

// Compressed: chunks of rows of a plane, shuffled (the float components; a byte needs no
// shuffling) and deflated. Every chunk is written once, in chunk order, by H5Dwrite_chunk:
// each is placed where the file ends then, so the file's bytes follow from the content alone.
// Direct chunk writes bypass the chunk cache: none is needed.
bool setDeflatedLayout(hid_t dcpl, hid_t dapl, const std::vector<hsize_t>& shape,
                       const ChunkLayout& layout, int level) {
    std::vector<hsize_t> chunk = {1, static_cast<hsize_t>(layout.rows),
                                  static_cast<hsize_t>(layout.cols)};
    const bool shuffled = shape.size() == 4;
    if (shuffled) chunk.push_back(shape[3]);
    return H5Pset_chunk(dcpl, static_cast<int>(chunk.size()), chunk.data()) >= 0 &&
           (!shuffled || H5Pset_shuffle(dcpl) >= 0) &&
           H5Pset_deflate(dcpl, static_cast<unsigned>(level)) >= 0 &&
           H5Pset_chunk_cache(dapl, 0, 0, 1.0) >= 0;
}

Handle createDataset(hid_t file, const fs::path& path, const char* name, hid_t fileType,
                     const std::vector<hsize_t>& shape, const ChunkLayout& layout,
                     const GradientCompression& compression) {
    const int rank = static_cast<int>(shape.size());
    Handle space = check(H5Screate_simple(rank, shape.data(), nullptr), H5Sclose, path,
                         std::string("cannot create the dataspace of '") + name + "'");
    Handle dcpl = check(H5Pcreate(H5P_DATASET_CREATE), H5Pclose, path,
                        std::string("cannot create dataset properties for '") + name + "'");
    Handle dapl = check(H5Pcreate(H5P_DATASET_ACCESS), H5Pclose, path,
                        std::string("cannot create dataset access properties for '") + name + "'");
    const int level = compression.deflateLevel;
    if (!(level == 0 ? setPlainLayout(dcpl.get(), dapl.get(), shape)
                     : setDeflatedLayout(dcpl.get(), dapl.get(), shape, layout, level)) ||
        H5Pset_obj_track_times(dcpl.get(), false) < 0)
        ioFail(path, std::string("cannot set the layout of '") + name + "'");
    return check(H5Dcreate2(file, name, fileType, space.get(), H5P_DEFAULT, dcpl.get(),
                            dapl.get()),
                 H5Dclose, path, std::string("cannot create dataset '") + name + "'");
}

// A scalar ASCII string attribute of fixed length, with no terminating NUL: VTK readers that
// read `Type` take its stored size as the length of the text (VTK 9.1 does not read it).
void writeStringAttribute(hid_t loc, const fs::path& path, const char* name,
                          const std::string& text) {
    const std::string what = std::string("cannot create attribute '") + name + "'";
    Handle type = check(H5Tcopy(H5T_C_S1), H5Tclose, path, what);
    if (H5Tset_size(type.get(), text.size()) < 0 ||
        H5Tset_strpad(type.get(), H5T_STR_NULLPAD) < 0 ||
        H5Tset_cset(type.get(), H5T_CSET_ASCII) < 0)
        ioFail(path, what);
    Handle space = check(H5Screate(H5S_SCALAR), H5Sclose, path, what);
    Handle attr = check(H5Acreate2(loc, name, type.get(), space.get(), H5P_DEFAULT, H5P_DEFAULT),
                        H5Aclose, path, what);
    if (H5Awrite(attr.get(), type.get(), text.data()) < 0)
        ioFail(path, std::string("cannot write attribute '") + name + "'");
}

Handle createGroup(hid_t file, const fs::path& path, const char* name) {
    const std::string what = std::string("cannot create group '") + name + "'";
    Handle gcpl = check(H5Pcreate(H5P_GROUP_CREATE), H5Pclose, path, what);
    if (H5Pset_obj_track_times(gcpl.get(), false) < 0) ioFail(path, what);
    return check(H5Gcreate2(file, name, H5P_DEFAULT, gcpl.get(), H5P_DEFAULT), H5Gclose, path,
                 what);
}

// Makes the file a VTKHDF ImageData file as well (the layout vtkHDFReader reads): a group
// /VTKHDF with the image's geometry, and /VTKHDF/PointData holding hard links to /gradient
// and /reliable, so the data is stored once and both names reach the same datasets. The
// datasets' C-order shapes, (nz, ny, nx[, 3]), are what VTKHDF asks for: x fastest, the
// components last. Written at creation, like everything but the data, so the bytes do not
// depend on the boxes written later.
void writeVtkHdf(hid_t file, const fs::path& path, const GridGeometry& geometry) {
    Handle group = createGroup(file, path, kVtkGroup);
    const hid_t g = group.get();
    const std::array<std::int64_t, 2> version = {1, 0};
    writeAttribute(g, path, "Version", H5T_STD_I64LE, H5T_NATIVE_INT64, version.data(), 2);
    writeStringAttribute(g, path, "Type", "ImageData");
    const Index3 d = geometry.dims;
    const std::array<std::int64_t, 6> extent = {0, d.x - 1, 0, d.y - 1, 0, d.z - 1};
    writeAttribute(g, path, "WholeExtent", H5T_STD_I64LE, H5T_NATIVE_INT64, extent.data(), 6);
    writeAttribute(g, path, "Origin", H5T_IEEE_F64LE, H5T_NATIVE_DOUBLE,
                   geometry.originMm.data());
    writeAttribute(g, path, "Spacing", H5T_IEEE_F64LE, H5T_NATIVE_DOUBLE,
                   geometry.spacingMm.data());
    // VTK's direction matrix, row by row: world = origin + D (index * spacing), whose column c
    // is directions[c]. Written for every grid: VTK 9.1's reader fails without it.
    std::array<double, 9> direction{};
    for (int r = 0; r < 3; ++r)
        for (int c = 0; c < 3; ++c) direction[3 * r + c] = geometry.directions[c][r];
    writeAttribute(g, path, "Direction", H5T_IEEE_F64LE, H5T_NATIVE_DOUBLE, direction.data(), 9);

    Handle pointData = createGroup(file, path, kVtkPointData);
    for (const auto& [target, link] : {std::pair{kGradient, kVtkGradient},
                                       std::pair{kReliable, kVtkReliable}})
        if (H5Lcreate_hard(file, target, file, link, H5P_DEFAULT, H5P_DEFAULT) < 0)
            ioFail(path, std::string("cannot link '") + link + "' to '" + target + "'");
}

// Writes box of a dataset whose leading axes are (nz, ny, nx) and whose optional last axis
// has `components` entries; data is the box in C order (x fastest, component fastest).
void writeHyperslab(hid_t dataset, const fs::path& path, const char* name, const Box& box,
                    int components, hid_t memType, const void* data) {
    const Index3 size = box.size();
    std::vector<hsize_t> start = {static_cast<hsize_t>(box.lo.z), static_cast<hsize_t>(box.lo.y),
                                  static_cast<hsize_t>(box.lo.x)};
    std::vector<hsize_t> count = {static_cast<hsize_t>(size.z), static_cast<hsize_t>(size.y),
                                  static_cast<hsize_t>(size.x)};
    if (components > 1) {
        start.push_back(0);
        count.push_back(static_cast<hsize_t>(components));
    }
    const int rank = static_cast<int>(count.size());
    Handle fileSpace = check(H5Dget_space(dataset), H5Sclose, path,
                             std::string("cannot get the dataspace of '") + name + "'");
    Handle memSpace = check(H5Screate_simple(rank, count.data(), nullptr), H5Sclose, path,
                            std::string("cannot create a memory dataspace for '") + name + "'");
    if (H5Sselect_hyperslab(fileSpace.get(), H5S_SELECT_SET, start.data(), nullptr, count.data(),
                            nullptr) < 0)
        ioFail(path, std::string("cannot select a box of '") + name + "'");
    if (H5Dwrite(dataset, memType, memSpace.get(), fileSpace.get(), H5P_DEFAULT, data) < 0)
        ioFail(path, std::string("cannot write to dataset '") + name + "'");
}

std::string boxText(const Box& b) {
    const auto v = [](const Index3& p) {
        return "(" + std::to_string(p.x) + "," + std::to_string(p.y) + "," + std::to_string(p.z) +
               ")";
    };
    return "[" + v(b.lo) + ", " + v(b.hi) + ")";
}

/// One chunk of both datasets as stored: its bytes and whether deflate ran.
struct EncodedChunk {
    std::vector<std::uint8_t> gradient, reliable;
    bool gradientDeflated = false, reliableDeflated = false;
};

/// A thread's compressor and the chunk it gathers.
struct ChunkWorker {
    explicit ChunkWorker(int level) : deflater(std::max(level, 1)) {}
    detail::ChunkDeflater deflater;
    std::vector<float> gradient;
    std::vector<std::uint8_t> reliable;
};

}  // namespace

GradientCompression parseGradientCompression(const std::string& text) {
    if (text == "none") return {};
    if (text == "deflate") return {GradientCompression::kDefaultDeflateLevel};
    if (text.size() == 9 && text.compare(0, 8, "deflate:") == 0 && text[8] >= '1' && text[8] <= '9')
        return {text[8] - '0'};
    throw ValueError("--gradients-compression '" + text +
                     "': expected none, deflate or deflate:L with a level L of 1 (fastest) ... 9");
}

std::string toString(const GradientCompression& c) {
    return c.deflateLevel == 0 ? "none" : "deflate:" + std::to_string(c.deflateLevel);
}

struct GradientH5Writer::Impl {
    Impl(const fs::path& p, const GridGeometry& g, const GradientCompression& c)
        : path(p), geometry(g), deflateLevel(c.deflateLevel), layout(g.dims),
          workers([level = c.deflateLevel] { return std::make_unique<ChunkWorker>(level); }) {}

    void storeRows(Index q0, Index q1, const float* gradientXYZ, const std::uint8_t* marks);
    void encodeChunk(Index q, Index tx, const float* rowGradient, const std::uint8_t* rowReliable,
                     EncodedChunk& out);
    void storeChunk(Index q, Index tx, const EncodedChunk& chunk);
    void storeRest();

    fs::path path;
    GridGeometry geometry;
    int deflateLevel;  // 0: none (cubic chunks through the chunk cache); the rest is deflate's
    ChunkLayout layout;
    Handle file, gradient, reliable;
    std::vector<float> rotated;  // a box's gradients in world axes, for a rotated grid
    Index storedPlanes = 0;      // planes [0, storedPlanes) are in the file
    std::unique_ptr<detail::BoxSpill> spill;  // boxes that came out of plane order
    oneapi::tbb::enumerable_thread_specific<std::unique_ptr<ChunkWorker>> workers;
    std::vector<EncodedChunk> batch;
};

// Chunk rows [q0, q1), whose vertices gradientXYZ and marks hold from firstVertex(q0) on:
// compressed a batch at a time on all threads, each batch stored in chunk order (gradient,
// then reliable, chunk by chunk), so the file does not depend on how the rows were batched.
void GradientH5Writer::Impl::storeRows(Index q0, Index q1, const float* gradientXYZ,
                                       const std::uint8_t* marks) {
    const Index base = layout.firstVertex(q0);
    for (Index b0 = q0; b0 < q1; b0 += layout.batchRows()) {
        const Index b1 = std::min(q1, b0 + layout.batchRows());
        const Index chunks = (b1 - b0) * layout.tilesX;
        batch.resize(static_cast<std::size_t>(chunks));
        oneapi::tbb::parallel_for(Index(0), chunks, [&](Index c) {
            const Index q = b0 + c / layout.tilesX;
            const auto at = static_cast<std::size_t>(layout.firstVertex(q) - base);
            encodeChunk(q, c % layout.tilesX, gradientXYZ + 3 * at, marks + at,
                        batch[static_cast<std::size_t>(c)]);
        });
        for (Index c = 0; c < chunks; ++c)
            storeChunk(b0 + c / layout.tilesX, c % layout.tilesX, batch[static_cast<std::size_t>(c)]);
    }
}

// Chunk tx of chunk row q, whose first vertex rowGradient and rowReliable point at: gathered
// (zeros beyond the grid's edge, as a chunk is always whole) and compressed.
void GradientH5Writer::Impl::encodeChunk(Index q, Index tx, const float* rowGradient,
                                         const std::uint8_t* rowReliable, EncodedChunk& out) {
    const Index3 d = layout.dims;
    const Index x0 = tx * layout.cols, y0 = (q % layout.tilesY) * layout.rows;
    const Index width = std::min(layout.cols, d.x - x0), height = std::min(layout.rows, d.y - y0);
    const auto n = static_cast<std::size_t>(layout.chunkVertices());
    ChunkWorker& w = *workers.local();
    w.gradient.assign(3 * n, 0.0f);
    w.reliable.assign(n, 0);
    for (Index j = 0; j < height; ++j) {
        const auto from = static_cast<std::size_t>(j * d.x + x0);
        const auto to = static_cast<std::size_t>(j * layout.cols);
        std::memcpy(w.gradient.data() + 3 * to, rowGradient + 3 * from,
                    static_cast<std::size_t>(3 * width) * sizeof(float));
        std::memcpy(w.reliable.data() + to, rowReliable + from, static_cast<std::size_t>(width));
    }
    const auto* bytes = reinterpret_cast<const std::uint8_t*>(w.gradient.data());
    out.gradientDeflated = w.deflater.encode(bytes, 3 * n * sizeof(float), sizeof(float), 3, out.gradient);
    out.reliableDeflated = w.deflater.encode(w.reliable.data(), n, 1, 1, out.reliable);
}

void GradientH5Writer::Impl::storeChunk(Index q, Index tx, const EncodedChunk& chunk) {
    const hsize_t offset[4] = {static_cast<hsize_t>(q / layout.tilesY),
                               static_cast<hsize_t>((q % layout.tilesY) * layout.rows),
                               static_cast<hsize_t>(tx * layout.cols), 0};
    // A filter's bit in the mask says it was skipped: deflate is the gradients' second
    // filter (after shuffle) and the marks' only one.
    const std::uint32_t gradientMask = chunk.gradientDeflated ? 0u : 2u;
    const std::uint32_t reliableMask = chunk.reliableDeflated ? 0u : 1u;
    if (H5Dwrite_chunk(gradient.get(), H5P_DEFAULT, gradientMask, offset, chunk.gradient.size(),
                       chunk.gradient.data()) < 0)
        ioFail(path, std::string("cannot write to dataset '") + kGradient + "'");
    if (H5Dwrite_chunk(reliable.get(), H5P_DEFAULT, reliableMask, offset, chunk.reliable.size(),
                       chunk.reliable.data()) < 0)
        ioFail(path, std::string("cannot write to dataset '") + kReliable + "'");
}

// The planes not stored yet, a batch at a time: what the spilled boxes hold, zeros elsewhere.
void GradientH5Writer::Impl::storeRest() {
    std::vector<float> g;
    std::vector<std::uint8_t> r;
    for (Index q0 = storedPlanes * layout.tilesY; q0 < layout.chunkRows(); q0 += layout.batchRows()) {
        const Index q1 = std::min(layout.chunkRows(), q0 + layout.batchRows());
        const Index first = layout.firstVertex(q0), last = layout.firstVertex(q1);
        g.assign(static_cast<std::size_t>(3 * (last - first)), 0.0f);
        r.assign(static_cast<std::size_t>(last - first), 0);
        if (spill) spill->fill(layout.dims, first, last, g.data(), r.data());
        storeRows(q0, q1, g.data(), r.data());
    }
    storedPlanes = layout.dims.z;
}

GradientH5Writer::GradientH5Writer(const fs::path& path, const GridGeometry& geometry,
                                   const GradientCompression& compression) {
    silenceHdf5();
    const Index3 d = geometry.dims;
    if (d.x <= 0 || d.y <= 0 || d.z <= 0)
        throw ValueError("gradients file '" + path.string() + "': grid dimensions " +
                         std::to_string(d.x) + "x" + std::to_string(d.y) + "x" +
                         std::to_string(d.z) + " must be positive");
    if (compression.deflateLevel < 0 || compression.deflateLevel > 9)
        throw ValueError("gradients file '" + path.string() + "': deflate level " +
                         std::to_string(compression.deflateLevel) + " is not in 0 (none) ... 9");
    mImpl = std::make_unique<Impl>(path, geometry, compression);

    Handle fcpl = check(H5Pcreate(H5P_FILE_CREATE), H5Pclose, path,
                        "cannot create file properties");
    Handle fapl = check(H5Pcreate(H5P_FILE_ACCESS), H5Pclose, path,
                        "cannot create file access properties");
    // No time stamps (the root group included: a file creation list is a group creation
    // list) and a pinned format, so identical content gives identical bytes and any
    // HDF5 >= 1.8 can read the file.
    if (H5Pset_obj_track_times(fcpl.get(), false) < 0 ||
        H5Pset_libver_bounds(fapl.get(), H5F_LIBVER_V18, H5F_LIBVER_V18) < 0)
        ioFail(path, "cannot set file properties");
    mImpl->file = Handle(H5Fcreate(path.c_str(), H5F_ACC_TRUNC, fcpl.get(), fapl.get()), H5Fclose);
    if (!mImpl->file.valid()) ioFail(path, "cannot create the file");

    const hid_t file = mImpl->file.get();
    const std::array<std::int64_t, 3> dims = {d.x, d.y, d.z};
    writeAttribute(file, path, "dims", H5T_STD_I64LE, H5T_NATIVE_INT64, dims.data());
    writeAttribute(file, path, "spacing", H5T_IEEE_F64LE, H5T_NATIVE_DOUBLE,
                   geometry.spacingMm.data());
    writeAttribute(file, path, "origin", H5T_IEEE_F64LE, H5T_NATIVE_DOUBLE,
                   geometry.originMm.data());
    // The gradients are in world axes; a file of a rotated or flipped grid says how its
    // axes lie (the unit world vectors of grid x, y, z, one after the other).
    if (!geometry.axisAligned())
        writeAttribute(file, path, "directions", H5T_IEEE_F64LE, H5T_NATIVE_DOUBLE,
                       geometry.directions.data(), 9);

    const auto nz = static_cast<hsize_t>(d.z), ny = static_cast<hsize_t>(d.y),
               nx = static_cast<hsize_t>(d.x);
    mImpl->gradient = createDataset(file, path, kGradient, H5T_IEEE_F32LE, {nz, ny, nx, 3},
                                    mImpl->layout, compression);
    mImpl->reliable = createDataset(file, path, kReliable, H5T_STD_U8LE, {nz, ny, nx},
                                    mImpl->layout, compression);
    writeVtkHdf(file, path, geometry);
}

GradientH5Writer::~GradientH5Writer() {
    if (!mImpl) return;
    try {
        close();
    } catch (...) {
        // Destructors must not throw; a caller that cares about the result calls close().
    }
}

GradientH5Writer::GradientH5Writer(GradientH5Writer&&) noexcept = default;
GradientH5Writer& GradientH5Writer::operator=(GradientH5Writer&& other) noexcept {
    if (this != &other) {
        if (mImpl) {
            try {
                close();
            } catch (...) {
            }
        }
        mImpl = std::move(other.mImpl);
    }
    return *this;
}

const GridGeometry& GradientH5Writer::geometry() const { return mImpl->geometry; }

std::uint64_t GradientH5Writer::memoryBytes(const Index3& dims,
                                            const GradientCompression& compression) {
    if (compression.deflateLevel == 0) {  // the chunk caches: one row of 32-plane chunks each
        const std::uint64_t row = 32 * static_cast<std::uint64_t>(dims.x * dims.y);
        return std::min<std::uint64_t>(row * 12, kChunkCacheBytes) +
               std::min<std::uint64_t>(row, kChunkCacheBytes);
    }
    const ChunkLayout layout(dims);
    const auto batch = static_cast<std::uint64_t>(
        std::min(dims.x * dims.y * dims.z, layout.batchRows() * layout.rows * dims.x));
    const auto threads = static_cast<std::uint64_t>(oneapi::tbb::this_task_arena::max_concurrency());
    // A batch gathered (close) and compressed, and each thread's chunk gathered and shuffled.
    return 2 * 13 * batch + threads * 2 * 13 * static_cast<std::uint64_t>(layout.chunkVertices());
}

void GradientH5Writer::writeBox(const Box& box, const float* gradientXYZ,
                                const std::uint8_t* reliable) {
    write(box, gradientXYZ, reliable, true);
}

void GradientH5Writer::writeBoxAsStored(const Box& box, const float* gradientXYZ,
                                        const std::uint8_t* reliable) {
    write(box, gradientXYZ, reliable, false);
}

void GradientH5Writer::write(const Box& box, const float* gradientXYZ, const std::uint8_t* reliable,
                             bool toWorld) {
    silenceHdf5();
    if (!mImpl || !mImpl->file.valid())
        throw IoError("gradients file '" + (mImpl ? mImpl->path.string() : std::string()) +
                      "': writeBox after close()");
    if (box.empty()) return;
    if (!mImpl->geometry.vertexBox().contains(box))
        throw ValueError("gradients file '" + mImpl->path.string() + "': box " + boxText(box) +
                         " is outside the grid " + boxText(mImpl->geometry.vertexBox()));
    if (!gradientXYZ || !reliable)
        throw ValueError("gradients file '" + mImpl->path.string() + "': null data for box " +
                         boxText(box));
    Impl& m = *mImpl;
    if (box.lo.z < m.storedPlanes)
        throw ValueError("gradients file '" + m.path.string() + "': box " + boxText(box) +
                         " reaches below plane " + std::to_string(m.storedPlanes) +
                         ", which the planes before it completed and stored");
    const GridGeometry& g = m.geometry;
    if (toWorld && !g.axisAligned()) {  // world gradient = D g (D orthonormal)
        m.rotated.resize(static_cast<std::size_t>(box.count()) * 3);
        for (std::size_t i = 0; i < m.rotated.size(); i += 3) {
            const Vec3d w = g.worldVector({gradientXYZ[i], gradientXYZ[i + 1], gradientXYZ[i + 2]});
            for (int c = 0; c < 3; ++c) m.rotated[i + c] = static_cast<float>(w[c]);
        }
        gradientXYZ = m.rotated.data();
    }
    if (m.deflateLevel == 0) {
        writeHyperslab(m.gradient.get(), m.path, kGradient, box, 3, H5T_NATIVE_FLOAT, gradientXYZ);
        writeHyperslab(m.reliable.get(), m.path, kReliable, box, 1, H5T_NATIVE_UINT8, reliable);
        return;
    }
    // Whole planes that continue the stored ones are stored now; anything else waits in the
    // scratch file until close().
    const bool wholePlanes = box.lo.x == 0 && box.lo.y == 0 && box.hi.x == g.dims.x &&
                             box.hi.y == g.dims.y;
    if (!m.spill && wholePlanes && box.lo.z == m.storedPlanes) {
        m.storeRows(box.lo.z * m.layout.tilesY, box.hi.z * m.layout.tilesY, gradientXYZ, reliable);
        m.storedPlanes = box.hi.z;
        return;
    }
    if (!m.spill) m.spill = std::make_unique<detail::BoxSpill>(m.path);
    m.spill->add(box, gradientXYZ, reliable);
}

void GradientH5Writer::close() {
    if (!mImpl || !mImpl->file.valid()) return;
    silenceHdf5();
    Impl& m = *mImpl;
    try {
        if (m.deflateLevel > 0) m.storeRest();
    } catch (...) {
        m.spill.reset();
        m.gradient.close();
        m.reliable.close();
        m.file.close();
        throw;
    }
    m.spill.reset();
    // Close everything even after a failure, then report the first one.
    const bool gradientOk = m.gradient.close();
    const bool reliableOk = m.reliable.close();
    const bool fileOk = m.file.close();
    if (!gradientOk) ioFail(m.path, std::string("cannot flush dataset '") + kGradient + "'");
    if (!reliableOk) ioFail(m.path, std::string("cannot flush dataset '") + kReliable + "'");
    if (!fileOk) ioFail(m.path, "cannot close the file");
}

// ------------------------------------------------------------------------------------------
// Reader

namespace {

std::vector<hsize_t> shapeOf(hid_t obj, bool isAttribute, const fs::path& path,
                             const std::string& what) {
    Handle space = check(isAttribute ? H5Aget_space(obj) : H5Dget_space(obj), H5Sclose, path,
                         "cannot get the dataspace of " + what);
    const int rank = H5Sget_simple_extent_ndims(space.get());
    if (rank < 0) formatFail(path, what + " has no simple dataspace");
    std::vector<hsize_t> shape(static_cast<std::size_t>(rank));
    if (rank > 0 && H5Sget_simple_extent_dims(space.get(), shape.data(), nullptr) < 0)
        formatFail(path, "cannot read the shape of " + what);
    return shape;
}

std::string shapeText(const std::vector<hsize_t>& s) {
    std::string t = "(";
    for (std::size_t i = 0; i < s.size(); ++i) t += (i ? ", " : "") + std::to_string(s[i]);
    return t + (s.size() == 1 ? ",)" : ")");
}

void readAttribute3(hid_t file, const fs::path& path, const char* name, hid_t memType,
                    void* out) {
    const std::string what = std::string("attribute '") + name + "'";
    const htri_t exists = H5Aexists(file, name);
    if (exists < 0) ioFail(path, "cannot look up " + what);
    if (exists == 0) formatFail(path, "has no root " + what);
    Handle attr = check(H5Aopen(file, name, H5P_DEFAULT), H5Aclose, path, "cannot open " + what);
    const std::vector<hsize_t> shape = shapeOf(attr.get(), true, path, what);
    if (shape != std::vector<hsize_t>{3})
        formatFail(path, what + " has shape " + shapeText(shape) + ", expected (3,)");
    if (H5Aread(attr.get(), memType, out) < 0)
        formatFail(path, "cannot read " + what + " as numbers");
}

// The optional 'directions' attribute (9 numbers); absent: the identity.
void readDirections(hid_t file, const fs::path& path, GridGeometry& geom) {
    const htri_t exists = H5Aexists(file, "directions");
    if (exists < 0) ioFail(path, "cannot look up attribute 'directions'");
    if (exists == 0) return;
    Handle attr = check(H5Aopen(file, "directions", H5P_DEFAULT), H5Aclose, path,
                        "cannot open attribute 'directions'");
    const std::vector<hsize_t> shape = shapeOf(attr.get(), true, path, "attribute 'directions'");
    if (shape != std::vector<hsize_t>{9})
        formatFail(path, "attribute 'directions' has shape " + shapeText(shape) +
                             ", expected (9,)");
    if (H5Aread(attr.get(), H5T_NATIVE_DOUBLE, geom.directions.data()) < 0)
        formatFail(path, "cannot read attribute 'directions' as numbers");
}

// Opens dataset `name`, checks its shape against `expected` and its type class.
Handle openDataset(hid_t file, const fs::path& path, const char* name,
                   const std::vector<hsize_t>& expected, H5T_class_t expectedClass) {
    const std::string what = std::string("dataset '") + name + "'";
    const htri_t exists = H5Lexists(file, name, H5P_DEFAULT);
    if (exists < 0) ioFail(path, "cannot look up " + what);
    if (exists == 0) formatFail(path, "has no " + what);
    Handle ds = check(H5Dopen2(file, name, H5P_DEFAULT), H5Dclose, path, "cannot open " + what);
    const std::vector<hsize_t> shape = shapeOf(ds.get(), false, path, what);
    if (shape != expected)
        formatFail(path, what + " has shape " + shapeText(shape) + ", expected " +
                             shapeText(expected) + " from attribute 'dims'");
    // HDF5 would convert any numeric type on read; an integer gradient or a float flag means
    // the file is not ours, so say so instead of converting.
    Handle type = check(H5Dget_type(ds.get()), H5Tclose, path, "cannot get the type of " + what);
    if (H5Tget_class(type.get()) != expectedClass)
        formatFail(path, what + " has " +
                             (expectedClass == H5T_FLOAT ? "a non-float type, expected float32"
                                                         : "a non-integer type, expected uint8"));
    return ds;
}

// Reads planes [z0, z1) of a dataset whose leading axes are (nz, ny, nx).
void readSlab(hid_t dataset, const fs::path& path, const char* name, Index z0, Index z1,
              hid_t memType, void* out) {
    Handle fileSpace = check(H5Dget_space(dataset), H5Sclose, path,
                             std::string("cannot get the dataspace of '") + name + "'");
    const int rank = H5Sget_simple_extent_ndims(fileSpace.get());
    std::vector<hsize_t> shape(static_cast<std::size_t>(rank));
    H5Sget_simple_extent_dims(fileSpace.get(), shape.data(), nullptr);
    std::vector<hsize_t> start(shape.size(), 0), count = shape;
    start[0] = static_cast<hsize_t>(z0);
    count[0] = static_cast<hsize_t>(z1 - z0);
    Handle memSpace = check(H5Screate_simple(rank, count.data(), nullptr), H5Sclose, path,
                            std::string("cannot create a memory dataspace for '") + name + "'");
    if (H5Sselect_hyperslab(fileSpace.get(), H5S_SELECT_SET, start.data(), nullptr, count.data(),
                            nullptr) < 0)
        ioFail(path, std::string("cannot select planes of '") + name + "'");
    if (H5Dread(dataset, memType, memSpace.get(), fileSpace.get(), H5P_DEFAULT, out) < 0)
        ioFail(path, std::string("cannot read dataset '") + name + "'");
}

}  // namespace

struct GradientH5Reader::Impl {
    fs::path path;
    GridGeometry geom;
    Handle file, gradient, reliable;
};

GradientH5Reader::GradientH5Reader(const fs::path& path) : mImpl(std::make_unique<Impl>()) {
    silenceHdf5();
    mImpl->path = path;
    std::error_code ec;
    if (!fs::is_regular_file(path, ec))
        throw IoError("gradients file '" + path.string() + "' " +
                      (fs::exists(path, ec) ? "is not a regular file" : "does not exist"));
    const htri_t isHdf5 = H5Fis_hdf5(path.c_str());
    if (isHdf5 < 0) ioFail(path, "cannot be read");
    if (isHdf5 == 0) formatFail(path, "is not an HDF5 file");
    mImpl->file = Handle(H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT), H5Fclose);
    if (!mImpl->file.valid()) ioFail(path, "cannot open the file");
    const hid_t file = mImpl->file.get();
    GridGeometry& geom = mImpl->geom;
    std::array<std::int64_t, 3> dims{};
    readAttribute3(file, path, "dims", H5T_NATIVE_INT64, dims.data());
    readAttribute3(file, path, "spacing", H5T_NATIVE_DOUBLE, geom.spacingMm.data());
    readAttribute3(file, path, "origin", H5T_NATIVE_DOUBLE, geom.originMm.data());
    readDirections(file, path, geom);
    if (dims[0] <= 0 || dims[1] <= 0 || dims[2] <= 0)
        formatFail(path, "attribute 'dims' is (" + std::to_string(dims[0]) + ", " +
                             std::to_string(dims[1]) + ", " + std::to_string(dims[2]) +
                             "), expected positive sizes");
    geom.dims = {dims[0], dims[1], dims[2]};
    const auto nz = static_cast<hsize_t>(dims[2]), ny = static_cast<hsize_t>(dims[1]),
               nx = static_cast<hsize_t>(dims[0]);
    mImpl->gradient = openDataset(file, path, kGradient, {nz, ny, nx, 3}, H5T_FLOAT);
    mImpl->reliable = openDataset(file, path, kReliable, {nz, ny, nx}, H5T_INTEGER);
}

GradientH5Reader::~GradientH5Reader() = default;

const GridGeometry& GradientH5Reader::geometry() const { return mImpl->geom; }

void GradientH5Reader::readPlanes(Index z0, Index z1, float* gradientXYZ, std::uint8_t* reliable) {
    silenceHdf5();
    if (z0 < 0 || z1 > mImpl->geom.dims.z || z1 <= z0)
        throw ValueError("gradients file '" + mImpl->path.string() + "': planes [" + std::to_string(z0) +
                         ", " + std::to_string(z1) + ") are not in the grid");
    readSlab(mImpl->gradient.get(), mImpl->path, kGradient, z0, z1, H5T_NATIVE_FLOAT, gradientXYZ);
    readSlab(mImpl->reliable.get(), mImpl->path, kReliable, z0, z1, H5T_NATIVE_UINT8, reliable);
}

GradientH5Contents readGradientH5(const fs::path& path) {
    GradientH5Reader reader(path);
    GradientH5Contents out;
    out.geom = reader.geometry();
    const auto n = static_cast<std::size_t>(out.geom.vertexCount());
    out.gradient.resize(n * 3);
    out.reliable.resize(n);
    reader.readPlanes(0, out.geom.dims.z, out.gradient.data(), out.reliable.data());
    return out;
}

}  // namespace sharpct::io
