// HDF5 volumes: a brick-level reader for any 3-D numeric dataset and a slab-by-slab writer.
//
// Conventions (see openHdf5Volume / createHdf5Writer in io/formats.hpp):
// - The dataset has shape (nz, ny, nx) in C order, so x is the fastest index, as in memory.
// - Geometry comes from attributes, looked up on the dataset first and then on the root group:
//     spacing          3 numbers, (x, y, z) order, millimetres (sharpct's own convention, the
//                      one the writer and gradients.h5 use)
//     ElementSpacing   3 numbers, (x, y, z) order, millimetres (MetaImage's name and order)
//     element_size_um  3 numbers, (z, y, x) order, micrometres (Fiji's HDF5 plugin and ilastik)
//     origin / Offset  3 numbers, (x, y, z) order, millimetres (Offset: MetaImage's name)
//     directions /     9 numbers: the unit world vectors of grid x, y, z, one after the other
//     TransformMatrix  (a rotation, possibly flipped; absent: the identity, which the writer
//                      then leaves out); MetaImage's name and order
//     isovalue         1 number: the isovalue hint
//   The first name found wins, in the order listed. Scalar string attributes of the dataset
//   become VolumeInfo::keyValues, which the writer stores the same way (round trips).

#include "sharpct/detail/file_readers.hpp"
#include "sharpct/error.hpp"
#include "sharpct/io/formats.hpp"

#include "hdf5_util.hpp"

#include <hdf5.h>
#include <signal.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <initializer_list>
#include <iostream>
#include <map>
#include <mutex>
#include <optional>
#include <set>
#include <sstream>
#include <string>
#include <system_error>
#include <utility>
#include <vector>

namespace sharpct::io {

namespace fs = std::filesystem;

namespace {

constexpr const char* kWriterDataset = "/volume";
constexpr hsize_t kWriteChunkEdge = 64;
// The writer makes a chunk layer (chunk depth x all of x,y) at most this big, so that one layer
// always fits in the chunk cache of writer and reader (see chooseWriteChunk).
constexpr std::size_t kWriteLayerBytes = std::size_t{64} << 20;
constexpr std::size_t kMinChunkCacheBytes = std::size_t{1} << 20;  // HDF5's own default
constexpr std::size_t kMaxChunkCacheBytes = std::size_t{256} << 20;
// Each slot is one pointer; a million slots cost 8 MiB, beyond which collisions are cheaper.
constexpr std::size_t kMaxChunkCacheSlots = std::size_t{1} << 20;

// Attribute names, in lookup order (see the top of this file for their conventions).
constexpr const char* kSpacingXyzMm = "spacing";
constexpr const char* kElementSpacingXyzMm = "ElementSpacing";
constexpr const char* kElementSizeZyxUm = "element_size_um";
constexpr const char* kOriginXyzMm = "origin";
constexpr const char* kOffsetXyzMm = "Offset";
constexpr const char* kIsovalue = "isovalue";
constexpr const char* kDirections = "directions";
constexpr const char* kTransformMatrix = "TransformMatrix";

bool isReservedAttribute(const std::string& name) {
    for (const char* r : {kSpacingXyzMm, kElementSpacingXyzMm, kElementSizeZyxUm, kOriginXyzMm,
                          kOffsetXyzMm, kIsovalue, kDirections, kTransformMatrix})
        if (name == r) return true;
    return false;
}

using detail::Handle;
using detail::hdf5Detail;
using detail::silenceHdf5;

// "HDF5 file 'a.h5'" or "HDF5 file 'a.h5', dataset '/d'": the subject of every message.
std::string subject(const std::string& path, const std::string& dataset = {}) {
    std::string s = "HDF5 file '" + path + "'";
    if (!dataset.empty()) s += ", dataset '" + dataset + "'";
    return s;
}

[[noreturn]] void ioFail(const std::string& who, const std::string& what) {
    throw IoError(who + ": " + what + hdf5Detail());
}
[[noreturn]] void formatFail(const std::string& who, const std::string& what) {
    throw FormatError(who + ": " + what + hdf5Detail());
}

Handle check(hid_t id, Handle::Closer closer, const std::string& who, const std::string& what) {
    if (id < 0) ioFail(who, what);
    return Handle(id, closer);
}

std::string shapeText(const std::vector<hsize_t>& s) {
    std::string t = "(";
    for (std::size_t i = 0; i < s.size(); ++i) t += (i ? ", " : "") + std::to_string(s[i]);
    return t + (s.size() == 1 ? ",)" : ")");
}

std::string boxText(const Box& b) {
    const auto v = [](const Index3& p) {
        return "(" + std::to_string(p.x) + "," + std::to_string(p.y) + "," + std::to_string(p.z) +
               ")";
    };
    return "[" + v(b.lo) + ", " + v(b.hi) + ")";
}

std::string numbersText(const std::vector<double>& v) {
    std::ostringstream s;
    s.precision(17);
    s << "(";
    for (std::size_t i = 0; i < v.size(); ++i) s << (i ? ", " : "") << v[i];
    s << ")";
    return s.str();
}

std::vector<hsize_t> shapeOf(hid_t dataset, const std::string& who) {
    Handle space = check(H5Dget_space(dataset), H5Sclose, who, "cannot get the dataspace");
    const int rank = H5Sget_simple_extent_ndims(space.get());
    if (rank < 0) formatFail(who, "has no simple dataspace");
    std::vector<hsize_t> shape(static_cast<std::size_t>(rank));
    if (rank > 0 && H5Sget_simple_extent_dims(space.get(), shape.data(), nullptr) < 0)
        formatFail(who, "cannot read the shape");
    return shape;
}

hid_t nativeType(ScalarType t) {
    switch (t) {
        case ScalarType::UInt8:
            return H5T_NATIVE_UINT8;
        case ScalarType::Int8:
            return H5T_NATIVE_INT8;
        case ScalarType::UInt16:
            return H5T_NATIVE_UINT16;
        case ScalarType::Int16:
            return H5T_NATIVE_INT16;
        case ScalarType::UInt32:
            return H5T_NATIVE_UINT32;
        case ScalarType::Int32:
            return H5T_NATIVE_INT32;
        case ScalarType::Float32:
            return H5T_NATIVE_FLOAT;
        case ScalarType::Float64:
            return H5T_NATIVE_DOUBLE;
    }
    throw ValueError("unknown scalar type");
}

// Little-endian standard types, so the file's bytes do not depend on the writing machine.
hid_t fileType(ScalarType t) {
    switch (t) {
        case ScalarType::UInt8:
            return H5T_STD_U8LE;
        case ScalarType::Int8:
            return H5T_STD_I8LE;
        case ScalarType::UInt16:
            return H5T_STD_U16LE;
        case ScalarType::Int16:
            return H5T_STD_I16LE;
        case ScalarType::UInt32:
            return H5T_STD_U32LE;
        case ScalarType::Int32:
            return H5T_STD_I32LE;
        case ScalarType::Float32:
            return H5T_IEEE_F32LE;
        case ScalarType::Float64:
            return H5T_IEEE_F64LE;
    }
    throw ValueError("unknown scalar type");
}

const char* typeClassName(H5T_class_t c) {
    switch (c) {
        case H5T_STRING:
            return "string";
        case H5T_BITFIELD:
            return "bitfield";
        case H5T_OPAQUE:
            return "opaque";
        case H5T_COMPOUND:
            return "compound";
        case H5T_REFERENCE:
            return "reference";
        case H5T_ENUM:
            return "enum";
        case H5T_VLEN:
            return "variable-length";
        case H5T_ARRAY:
            return "array";
        case H5T_TIME:
            return "time";
        default:
            return "non-numeric";
    }
}

// The sample type for a dataset's file type; HDF5 converts byte order (and any integer
// precision below the storage size) when reading into the matching native type.
ScalarType scalarTypeFromHdf5(hid_t type, const std::string& who) {
    constexpr const char* kExpected = " (expected 8-, 16- or 32-bit integers, float32 or float64)";
    const H5T_class_t cls = H5Tget_class(type);
    const std::size_t size = H5Tget_size(type);
    if (cls == H5T_INTEGER) {
        const bool isSigned = H5Tget_sign(type) == H5T_SGN_2;
        switch (size) {
            case 1:
                return isSigned ? ScalarType::Int8 : ScalarType::UInt8;
            case 2:
                return isSigned ? ScalarType::Int16 : ScalarType::UInt16;
            case 4:
                return isSigned ? ScalarType::Int32 : ScalarType::UInt32;
            default:
                break;
        }
        formatFail(who, std::string("has unsupported type ") + (isSigned ? "int" : "uint") +
                            std::to_string(8 * size) + kExpected);
    }
    if (cls == H5T_FLOAT) {
        if (size == 4) return ScalarType::Float32;
        if (size == 8) return ScalarType::Float64;
        formatFail(who, "has unsupported type float" + std::to_string(8 * size) + kExpected);
    }
    formatFail(who, std::string("has unsupported type (") + typeClassName(cls) + ")" + kExpected);
}

struct DatasetEntry {
    std::string name;  // absolute, e.g. "/scan/data"
    std::vector<hsize_t> shape;
};

// Every dataset reachable by hard links from the root, in name order. Soft and external links
// are skipped: they either point at a dataset already listed or leave the file.
std::vector<DatasetEntry> listDatasets(hid_t file, const std::string& path) {
    std::vector<std::string> names;
    // The callback only collects names: no exception may cross HDF5's C frames.
    const herr_t rc = H5Lvisit(
        file, H5_INDEX_NAME, H5_ITER_INC,
        [](hid_t, const char* name, const H5L_info_t* info, void* out) -> herr_t {
            try {
                if (info && info->type == H5L_TYPE_HARD)
                    static_cast<std::vector<std::string>*>(out)->push_back(name);
                return 0;
            } catch (...) {
                return -1;
            }
        },
        &names);
    if (rc < 0) ioFail(subject(path), "cannot list the objects of the file");
    std::vector<DatasetEntry> datasets;
    for (const std::string& n : names) {
        Handle obj(H5Oopen(file, n.c_str(), H5P_DEFAULT), H5Oclose);
        if (!obj.valid()) {
            H5Eclear2(H5E_DEFAULT);
            continue;
        }
        if (H5Iget_type(obj.get()) != H5I_DATASET) continue;
        const std::string name = "/" + n;
        datasets.push_back({name, shapeOf(obj.get(), subject(path, name))});
    }
    return datasets;
}

std::string datasetListText(const std::vector<DatasetEntry>& datasets) {
    std::string t;
    for (const DatasetEntry& d : datasets)
        t += (t.empty() ? "" : ", ") + d.name + " " + shapeText(d.shape);
    return t.empty() ? "none" : t;
}

// True if every component of the absolute path `name` exists. H5Lexists on "/a/b" fails,
// rather than answering false, when "/a" is missing, so the path is checked step by step.
bool linkExists(hid_t file, const std::string& name) {
    std::size_t pos = 0;
    while (pos != std::string::npos) {
        pos = name.find('/', pos + 1);
        const std::string prefix = name.substr(0, pos);
        if (prefix.size() <= 1) continue;
        if (H5Lexists(file, prefix.c_str(), H5P_DEFAULT) <= 0) {
            H5Eclear2(H5E_DEFAULT);
            return false;
        }
    }
    return true;
}

std::size_t nextPrime(std::size_t n) {
    const auto isPrime = [](std::size_t v) {
        if (v < 2) return false;
        for (std::size_t d = 2; d * d <= v; ++d)
            if (v % d == 0) return false;
        return true;
    };
    while (!isPrime(n)) ++n;
    return n;
}

struct ChunkCache {
    std::size_t bytes = kMinChunkCacheBytes;
    std::size_t slots = 521;  // HDF5's default
};

// A cache that holds `layers` layers of chunks (one chunk deep in z, all of x and y), bounded
// to [1 MiB, 256 MiB]. Slots: a prime about 100x the chunks held. HDF5 hashes a chunk by its
// linear index modulo the slot count, and a colliding chunk evicts the resident one however
// recently it was used; with that many slots, chunks of one layer (consecutive indices) never
// collide and layers collide only ~100 layers apart.
ChunkCache chunkCacheFor(const std::array<hsize_t, 3>& dims, const std::array<hsize_t, 3>& chunk,
                         std::size_t sampleBytes, std::size_t layers) {
    const auto ceilDiv = [](hsize_t a, hsize_t b) { return (a + b - 1) / b; };
    const std::size_t chunkBytes =
        static_cast<std::size_t>(chunk[0] * chunk[1] * chunk[2]) * sampleBytes;
    const auto perLayer =
        static_cast<std::size_t>(ceilDiv(dims[1], chunk[1]) * ceilDiv(dims[2], chunk[2]));
    ChunkCache c;
    const double want = static_cast<double>(chunkBytes) * static_cast<double>(perLayer) *
                        static_cast<double>(layers);
    c.bytes = static_cast<std::size_t>(std::clamp(want, static_cast<double>(kMinChunkCacheBytes),
                                                  static_cast<double>(kMaxChunkCacheBytes)));
    const std::size_t held =
        std::max<std::size_t>(1, c.bytes / std::max<std::size_t>(1, chunkBytes));
    c.slots = nextPrime(std::min(held * 100, kMaxChunkCacheSlots));
    return c;
}

// Reads a numeric attribute as doubles; nullopt if `obj` has none of that name.
std::optional<std::vector<double>> numericAttribute(hid_t obj, const char* name,
                                                    const std::string& who) {
    const std::string what = std::string("attribute '") + name + "'";
    const htri_t exists = H5Aexists(obj, name);
    if (exists < 0) ioFail(who, "cannot look up " + what);
    if (exists == 0) return std::nullopt;
    Handle attr = check(H5Aopen(obj, name, H5P_DEFAULT), H5Aclose, who, "cannot open " + what);
    Handle type = check(H5Aget_type(attr.get()), H5Tclose, who, "cannot get the type of " + what);
    const H5T_class_t cls = H5Tget_class(type.get());
    if (cls != H5T_INTEGER && cls != H5T_FLOAT)
        formatFail(who, what + " is " + typeClassName(cls) + ", expected numbers");
    Handle space =
        check(H5Aget_space(attr.get()), H5Sclose, who, "cannot get the dataspace of " + what);
    const hssize_t n = H5Sget_simple_extent_npoints(space.get());
    if (n < 0) formatFail(who, "cannot count the values of " + what);
    std::vector<double> values(static_cast<std::size_t>(n));
    if (n > 0 && H5Aread(attr.get(), H5T_NATIVE_DOUBLE, values.data()) < 0)
        formatFail(who, "cannot read " + what + " as numbers");
    return values;
}

// Scalar string attributes of `obj` (fixed or variable length); others are skipped, since
// key/value metadata is optional and never worth failing an open for.
std::map<std::string, std::string> stringAttributes(hid_t obj) {
    std::vector<std::string> names;
    hsize_t index = 0;
    const herr_t rc = H5Aiterate2(
        obj, H5_INDEX_NAME, H5_ITER_INC, &index,
        [](hid_t, const char* name, const H5A_info_t*, void* out) -> herr_t {
            try {
                static_cast<std::vector<std::string>*>(out)->push_back(name);
                return 0;
            } catch (...) {
                return -1;
            }
        },
        &names);
    std::map<std::string, std::string> values;
    if (rc < 0) {
        H5Eclear2(H5E_DEFAULT);
        return values;
    }
    for (const std::string& name : names) {
        if (isReservedAttribute(name)) continue;
        Handle attr(H5Aopen(obj, name.c_str(), H5P_DEFAULT), H5Aclose);
        if (!attr.valid()) continue;
        Handle type(H5Aget_type(attr.get()), H5Tclose);
        Handle space(H5Aget_space(attr.get()), H5Sclose);
        if (!type.valid() || !space.valid() || H5Tget_class(type.get()) != H5T_STRING ||
            H5Sget_simple_extent_npoints(space.get()) != 1)
            continue;
        Handle memType(H5Tcopy(H5T_C_S1), H5Tclose);
        if (!memType.valid()) continue;
        if (H5Tis_variable_str(type.get()) > 0) {
            char* text = nullptr;
            // Same character set as the file (h5py writes UTF-8): HDF5 converts no charsets.
            if (H5Tset_size(memType.get(), H5T_VARIABLE) >= 0 &&
                H5Tset_cset(memType.get(), H5Tget_cset(type.get())) >= 0 &&
                H5Aread(attr.get(), memType.get(), &text) >= 0 && text)
                values[name] = text;
            if (text) H5free_memory(text);
        } else {
            const std::size_t size = H5Tget_size(type.get());
            std::vector<char> text(size + 1, '\0');
            // Read in the file's own type: converting to a NUL-terminated memory type of the
            // same size would drop the last character of a NUL-padded string.
            if (size > 0 && H5Aread(attr.get(), type.get(), text.data()) >= 0)
                values[name] = std::string(text.data());  // stops at the first NUL (padding)
        }
    }
    H5Eclear2(H5E_DEFAULT);
    return values;
}

// ------------------------------------------------------------------------------------------
// Reader

class Hdf5VolumeReader final : public VolumeReader {
public:
    Hdf5VolumeReader(const std::string& path, const std::string& dataset);
    void readBox(const Box& box, void* out) override;

private:
    void openFile();
    void checkStorageHoldsTheSamples(hid_t ds, hid_t dcpl, const std::vector<hsize_t>& shape) const;
    void checkUnfilteredSizes(hid_t ds, hid_t dcpl, int nFilters, long double samples, long double stored) const;
    std::string chooseDataset(const std::string& requested);
    void readGeometry();

    std::string mPath;
    std::string mDataset;  // absolute name of the dataset read
    std::string mWho;      // subject(mPath, mDataset)
    Handle mFile;
    Handle mData;
    Handle mFileSpace;
    hid_t mMemType = H5I_INVALID_HID;  // a library constant: never closed
    std::size_t mFileSampleBytes = 0;
};

Hdf5VolumeReader::Hdf5VolumeReader(const std::string& path, const std::string& dataset)
    : mPath(path) {
    silenceHdf5();
    openFile();
    mDataset = chooseDataset(dataset);
    mWho = subject(mPath, mDataset);

    // Inspect the dataset, then close it: the chunk cache is fixed when a dataset is first
    // opened, and its size depends on the chunk shape read here.
    Handle dapl = check(H5Pcreate(H5P_DATASET_ACCESS), H5Pclose, mWho,
                        "cannot create dataset access properties");
    {
        Handle ds = check(H5Dopen2(mFile.get(), mDataset.c_str(), H5P_DEFAULT), H5Dclose, mWho,
                          "cannot open the dataset");
        const std::vector<hsize_t> shape = shapeOf(ds.get(), mWho);
        if (shape.size() != 3)
            formatFail(mWho, "is " + std::to_string(shape.size()) + "-D with shape " +
                                 shapeText(shape) +
                                 ", expected a 3-D dataset of shape (nz, ny, nx)");
        if (shape[0] == 0 || shape[1] == 0 || shape[2] == 0)
            formatFail(mWho, "is empty (shape " + shapeText(shape) + ")");
        Handle type = check(H5Dget_type(ds.get()), H5Tclose, mWho, "cannot get the sample type");
        mInfo.type = scalarTypeFromHdf5(type.get(), mWho);
        mFileSampleBytes = H5Tget_size(type.get());
        mMemType = nativeType(mInfo.type);
        mInfo.geometry.dims = {static_cast<Index>(shape[2]), static_cast<Index>(shape[1]),
                               static_cast<Index>(shape[0])};

        Handle dcpl = check(H5Dget_create_plist(ds.get()), H5Pclose, mWho,
                            "cannot get the creation properties");
        checkStorageHoldsTheSamples(ds.get(), dcpl.get(), shape);
        if (H5Pget_layout(dcpl.get()) == H5D_CHUNKED) {
            // A missing filter (e.g. a Blosc- or LZ4-compressed file without its plugin)
            // otherwise surfaces at the first readBox as a bare "read failed".
            const int nFilters = H5Pget_nfilters(dcpl.get());
            for (int i = 0; i < nFilters; ++i) {
                unsigned flags = 0, config = 0;
                std::size_t nValues = 8;
                std::array<unsigned, 8> values{};
                std::array<char, 64> name{};
                const H5Z_filter_t id =
                    H5Pget_filter2(dcpl.get(), static_cast<unsigned>(i), &flags, &nValues,
                                   values.data(), name.size(), name.data(), &config);
                if (id < 0) ioFail(mWho, "cannot read the filter pipeline");
                if (H5Zfilter_avail(id) <= 0)
                    formatFail(mWho, "is compressed with HDF5 filter " + std::to_string(id) +
                                         " ('" + std::string(name.data()) +
                                         "'), which this HDF5 library cannot decode (is its "
                                         "plugin on HDF5_PLUGIN_PATH?)");
            }
            std::array<hsize_t, 3> chunk{};
            if (H5Pget_chunk(dcpl.get(), 3, chunk.data()) != 3)
                formatFail(mWho, "has an unreadable chunk shape");
            // The engine reads z-slabs in increasing z, each starting up to kMaxBackPlanes
            // before the end of the previous one, i.e. usually inside the last chunk layer
            // read, and may read a slab as several sub-boxes. Two layers of chunks across all
            // of x,y let those re-reads hit decoded chunks instead of reading (and
            // decompressing) them again; w0 = 0 makes eviction pure LRU, which in forward
            // streaming drops the oldest (lowest) layer first. Layers bigger than the bound
            // are simply read again: correct, only slower.
            const ChunkCache cache =
                chunkCacheFor({shape[0], shape[1], shape[2]}, chunk, mFileSampleBytes, 2);
            if (H5Pset_chunk_cache(dapl.get(), cache.slots, cache.bytes, 0.0) < 0)
                ioFail(mWho, "cannot set the chunk cache");
        }
    }
    mData = check(H5Dopen2(mFile.get(), mDataset.c_str(), dapl.get()), H5Dclose, mWho,
                  "cannot open the dataset");
    mFileSpace = check(H5Dget_space(mData.get()), H5Sclose, mWho, "cannot get the dataspace");

    mInfo.sourcePath = mPath;
    mInfo.format = "hdf5";
    readGeometry();
    mInfo.keyValues = stringAttributes(mData.get());
}

void Hdf5VolumeReader::checkUnfilteredSizes(hid_t ds, hid_t dcpl, int nFilters, long double samples,
                                            long double stored) const {
    // Unfiltered data has one size: libhdf5 copies a whole chunk (or the compact data) out of
    // what it read of the stored size, past its buffer where a corrupt file stores fewer bytes.
    const H5D_layout_t layout = H5Pget_layout(dcpl);
    if (layout == H5D_COMPACT && stored != samples)
        formatFail(mWho, "holds " + std::to_string(static_cast<std::uint64_t>(stored)) +
                             " bytes of compact data for " + std::to_string(static_cast<std::uint64_t>(samples)) +
                             " bytes of samples: the file is corrupt");
    if (layout != H5D_CHUNKED || nFilters != 0) return;
    hsize_t chunk[3] = {0, 0, 0}, chunks = 0;
    const Handle space = check(H5Dget_space(ds), H5Sclose, mWho, "cannot get the dataspace");
    if (H5Pget_chunk(dcpl, 3, chunk) != 3 || H5Dget_num_chunks(ds, space.get(), &chunks) < 0)
        ioFail(mWho, "cannot read the chunk layout");
    const long double chunkBytes = static_cast<long double>(chunk[0]) * chunk[1] * chunk[2] *
                                   static_cast<long double>(mFileSampleBytes);
    if (stored != chunkBytes * static_cast<long double>(chunks))
        formatFail(mWho, "stores " + std::to_string(static_cast<std::uint64_t>(stored)) + " bytes in " +
                             std::to_string(chunks) + " unfiltered chunks of " +
                             std::to_string(static_cast<std::uint64_t>(chunkBytes)) +
                             " bytes: a chunk's size is corrupt");
}

void Hdf5VolumeReader::checkStorageHoldsTheSamples(hid_t ds, hid_t dcpl,
                                                   const std::vector<hsize_t>& shape) const {
    // What the stored bytes can expand to: 1 without filters, 1032 with deflate (zlib's
    // bound), shuffle and checksums neutral; with any other filter there is no bound to check.
    long double ratio = 1.0L;
    const int nFilters = H5Pget_layout(dcpl) == H5D_CHUNKED ? H5Pget_nfilters(dcpl) : 0;
    for (int i = 0; i < nFilters; ++i) {
        unsigned flags = 0;
        std::size_t nValues = 0;
        const H5Z_filter_t id = H5Pget_filter2(dcpl, static_cast<unsigned>(i), &flags, &nValues,
                                               nullptr, 0, nullptr, nullptr);
        if (id == H5Z_FILTER_DEFLATE) ratio *= 1032.0L;
        else if (id != H5Z_FILTER_SHUFFLE && id != H5Z_FILTER_FLETCHER32) return;
    }
    const long double samples = static_cast<long double>(shape[0]) * shape[1] * shape[2] *
                                static_cast<long double>(mFileSampleBytes);
    const auto stored = static_cast<long double>(H5Dget_storage_size(ds));
    checkUnfilteredSizes(ds, dcpl, nFilters, samples, stored);
    // A dataset whose chunks were never written reads as its fill value everywhere: a 1 KB
    // file of "3000^3 samples" would be streamed for minutes to find nothing.
    if (samples > ratio * stored + 65536.0L) {
        char text[64];  // the product of the shape may exceed any integer type
        std::snprintf(text, sizeof text, "%.0Lf", samples);
        formatFail(mWho, "stores " + std::to_string(static_cast<std::uint64_t>(stored)) + " bytes for " +
                             text + " bytes of samples (shape " + shapeText(shape) +
                             "): the rest was never written and would read as the fill value");
    }
}

void Hdf5VolumeReader::openFile() {
    std::error_code ec;
    if (!fs::is_regular_file(mPath, ec))
        throw IoError(subject(mPath) +
                      (fs::exists(mPath, ec) ? " is not a regular file" : " does not exist"));
    const htri_t isHdf5 = H5Fis_hdf5(mPath.c_str());
    if (isHdf5 < 0) ioFail(subject(mPath), "cannot be read");
    if (isHdf5 == 0) formatFail(subject(mPath), "is not an HDF5 file");
    Handle fapl = check(H5Pcreate(H5P_FILE_ACCESS), H5Pclose, subject(mPath),
                        "cannot create file access properties");
#if H5_VERSION_GE(1, 10, 7)
    // Keep HDF5's file locking, but do not fail on file systems without locks (NFS, Lustre
    // and the like), where CT volumes usually live; we only read.
    if (H5Pset_file_locking(fapl.get(), true, true) < 0)
        ioFail(subject(mPath), "cannot set file locking");
#endif
    mFile = Handle(H5Fopen(mPath.c_str(), H5F_ACC_RDONLY, fapl.get()), H5Fclose);
    if (!mFile.valid()) ioFail(subject(mPath), "cannot open the file");
}

std::string Hdf5VolumeReader::chooseDataset(const std::string& requested) {
    if (requested.empty() || requested == "/") {
        const std::vector<DatasetEntry> all = listDatasets(mFile.get(), mPath);
        std::vector<DatasetEntry> volumes;
        for (const DatasetEntry& d : all)
            if (d.shape.size() == 3) volumes.push_back(d);
        if (volumes.empty())
            formatFail(subject(mPath),
                       "has no 3-D dataset (datasets found: " + datasetListText(all) + ")");
        if (volumes.size() > 1)
            formatFail(subject(mPath), "has several 3-D datasets (" + datasetListText(volumes) +
                                           "); name one as '" + mPath + ":" + volumes[0].name +
                                           "'");
        return volumes[0].name;
    }
    const std::string name = requested[0] == '/' ? requested : "/" + requested;
    if (!linkExists(mFile.get(), name)) {
        std::string have;
        for (const DatasetEntry& d : listDatasets(mFile.get(), mPath))
            if (d.shape.size() == 3) have += (have.empty() ? "" : ", ") + d.name;
        formatFail(subject(mPath), "has no dataset '" + name + "' (3-D datasets in the file: " +
                                       (have.empty() ? "none" : have) + ")");
    }
    Handle obj = check(H5Oopen(mFile.get(), name.c_str(), H5P_DEFAULT), H5Oclose, subject(mPath),
                       "cannot open '" + name + "'");
    if (H5Iget_type(obj.get()) != H5I_DATASET)
        formatFail(subject(mPath), "'" + name + "' is a group or named type, not a dataset");
    return name;
}

void Hdf5VolumeReader::readGeometry() {
    struct Place {
        hid_t obj;
        std::string who;
    };
    // Dataset attributes override root ones: a file may hold several volumes, each with its
    // own geometry, under one root default.
    const std::array<Place, 2> places = {Place{mData.get(), mWho},
                                         Place{mFile.get(), subject(mPath) + " (root group)"}};
    struct Found {
        std::vector<double> values;
        std::string name;
        std::string who;  // for messages: "<subject>: attribute '<name>'"
    };
    const auto find = [&](std::initializer_list<const char*> names) -> std::optional<Found> {
        for (const Place& p : places)
            for (const char* name : names)
                if (auto v = numericAttribute(p.obj, name, p.who))
                    return Found{*v, name, p.who + ": attribute '" + name + "'"};
        return std::nullopt;
    };
    const auto finite = [](const std::vector<double>& v) {
        return std::all_of(v.begin(), v.end(), [](double x) { return std::isfinite(x); });
    };

    if (auto s = find({kSpacingXyzMm, kElementSpacingXyzMm, kElementSizeZyxUm})) {
        const std::vector<double>& v = s->values;
        if (v.size() != 3 || !finite(v) ||
            !std::all_of(v.begin(), v.end(), [](double x) { return x > 0; }))
            throw FormatError(s->who + " is " + numbersText(v) + ", expected 3 positive spacings");
        if (s->name == kElementSizeZyxUm)
            mInfo.geometry.spacingMm = {v[2] / 1000.0, v[1] / 1000.0, v[0] / 1000.0};
        else
            mInfo.geometry.spacingMm = {v[0], v[1], v[2]};
    } else {
        sharpct::detail::warn(mWho + " has no spacing attribute ('" + kSpacingXyzMm + "', '" +
                              kElementSpacingXyzMm + "' or '" + kElementSizeZyxUm + "'); using 1 mm");
    }
    if (auto o = find({kOriginXyzMm, kOffsetXyzMm})) {
        const std::vector<double>& v = o->values;
        if (v.size() != 3 || !finite(v))
            throw FormatError(o->who + " is " + numbersText(v) +
                              ", expected 3 finite numbers (x, y, z)");
        mInfo.geometry.originMm = {v[0], v[1], v[2]};
    }
    if (auto m = find({kDirections, kTransformMatrix})) {
        const std::vector<double>& v = m->values;
        if (v.size() != 9 || !finite(v))
            throw FormatError(m->who + " is " + numbersText(v) +
                              ", expected 9 finite numbers (the directions of x, y, z)");
        for (int i = 0; i < 9; ++i) mInfo.geometry.directions[i / 3][i % 3] = v[i];
        checkDirections(mInfo.geometry, m->who);
    }
    if (auto iso = find({kIsovalue})) {
        if (iso->values.size() != 1 || !finite(iso->values))
            throw FormatError(iso->who + " is " + numbersText(iso->values) +
                              ", expected one finite number");
        mInfo.isovalueHint = iso->values[0];
    }
}

void Hdf5VolumeReader::readBox(const Box& box, void* out) {
    silenceHdf5();
    if (box.empty()) return;
    if (!mInfo.geometry.vertexBox().contains(box))
        throw ValueError(mWho + ": box " + boxText(box) + " is outside the grid " +
                         boxText(mInfo.geometry.vertexBox()));
    if (!out) throw ValueError(mWho + ": null output buffer for box " + boxText(box));
    const Index3 size = box.size();
    const std::array<hsize_t, 3> start = {static_cast<hsize_t>(box.lo.z),
                                          static_cast<hsize_t>(box.lo.y),
                                          static_cast<hsize_t>(box.lo.x)};
    const std::array<hsize_t, 3> count = {
        static_cast<hsize_t>(size.z), static_cast<hsize_t>(size.y), static_cast<hsize_t>(size.x)};
    Handle memSpace = check(H5Screate_simple(3, count.data(), nullptr), H5Sclose, mWho,
                            "cannot create a memory dataspace");
    if (H5Sselect_hyperslab(mFileSpace.get(), H5S_SELECT_SET, start.data(), nullptr, count.data(),
                            nullptr) < 0)
        ioFail(mWho, "cannot select box " + boxText(box));
    if (H5Dread(mData.get(), mMemType, memSpace.get(), mFileSpace.get(), H5P_DEFAULT, out) < 0)
        ioFail(mWho, "cannot read box " + boxText(box));
    mBytesRead += static_cast<std::uint64_t>(box.count()) * mFileSampleBytes;
    checkSamples(box, out, mPath + ":" + mDataset);
}

// ------------------------------------------------------------------------------------------
// Writer

// Chunks of 64 x 64 in x,y (bounded by the dims) and as deep in z as fits a 64 MiB layer,
// up to 64. Slabs arrive in z order: a chunk is complete only when its last plane arrives,
// so the writer's cache must hold a whole layer of chunks for each chunk to be assembled in
// memory and written once. Capping the layer keeps that true for any plane size (a 4096^2
// float plane gets 1-deep chunks), and lets the reader's two-layer cache hold our files too.
std::array<hsize_t, 3> chooseWriteChunk(const Index3& dims, std::size_t sampleBytes) {
    const auto nx = static_cast<hsize_t>(dims.x), ny = static_cast<hsize_t>(dims.y),
               nz = static_cast<hsize_t>(dims.z);
    const hsize_t cx = std::min(nx, kWriteChunkEdge), cy = std::min(ny, kWriteChunkEdge);
    const auto ceilDiv = [](hsize_t a, hsize_t b) { return (a + b - 1) / b; };
    // Bytes of one plane of whole chunks (the padded extent HDF5 actually caches).
    const hsize_t planeBytes = ceilDiv(nx, cx) * cx * ceilDiv(ny, cy) * cy * sampleBytes;
    const hsize_t depth = std::max<hsize_t>(1, kWriteLayerBytes / std::max<hsize_t>(1, planeBytes));
    return {std::min({nz, kWriteChunkEdge, depth}), cy, cx};
}

class Hdf5VolumeWriter final : public VolumeWriter {
public:
    Hdf5VolumeWriter(const std::string& path, const VolumeInfo& info);
    ~Hdf5VolumeWriter() override;
    void writeSlab(Index z0, Index z1, const void* data) override;
    void close() override;

private:
    void writeAttributes();

    std::string mPath;
    std::string mWho;
    VolumeInfo mInfo;
    Handle mFile;
    Handle mData;
    Index mNextZ = 0;
    bool mClosed = false;
};

void writeNumberAttribute(hid_t obj, const std::string& who, const char* name,
                          const std::vector<double>& values, bool scalar) {
    const auto n = static_cast<hsize_t>(values.size());
    const std::string what = std::string("cannot write attribute '") + name + "'";
    Handle space = check(scalar ? H5Screate(H5S_SCALAR) : H5Screate_simple(1, &n, nullptr),
                         H5Sclose, who, what);
    Handle attr =
        check(H5Acreate2(obj, name, H5T_IEEE_F64LE, space.get(), H5P_DEFAULT, H5P_DEFAULT),
              H5Aclose, who, what);
    if (H5Awrite(attr.get(), H5T_NATIVE_DOUBLE, values.data()) < 0) ioFail(who, what);
}

void writeStringAttribute(hid_t obj, const std::string& who, const std::string& name,
                          const std::string& value) {
    const std::string what = "cannot write attribute '" + name + "'";
    Handle space = check(H5Screate(H5S_SCALAR), H5Sclose, who, what);
    Handle type = check(H5Tcopy(H5T_C_S1), H5Tclose, who, what);
    // Fixed length, NUL-padded: variable-length strings live in the global heap, whose layout
    // is not as stable, and every HDF5 reader handles fixed strings.
    if (H5Tset_size(type.get(), std::max<std::size_t>(1, value.size())) < 0 ||
        H5Tset_strpad(type.get(), H5T_STR_NULLPAD) < 0)
        ioFail(who, what);
    Handle attr =
        check(H5Acreate2(obj, name.c_str(), type.get(), space.get(), H5P_DEFAULT, H5P_DEFAULT),
              H5Aclose, who, what);
    std::vector<char> bytes(std::max<std::size_t>(1, value.size()), '\0');
    std::copy(value.begin(), value.end(), bytes.begin());
    if (H5Awrite(attr.get(), type.get(), bytes.data()) < 0) ioFail(who, what);
}

Hdf5VolumeWriter::Hdf5VolumeWriter(const std::string& path, const VolumeInfo& info)
    : mPath(path), mWho(subject(path, kWriterDataset)), mInfo(info) {
    silenceHdf5();
    const Index3 d = info.geometry.dims;
    if (d.x <= 0 || d.y <= 0 || d.z <= 0)
        throw ValueError(subject(path) + ": volume dimensions " + std::to_string(d.x) + "x" +
                         std::to_string(d.y) + "x" + std::to_string(d.z) + " must be positive");
    for (double s : info.geometry.spacingMm)
        if (!std::isfinite(s) || s <= 0)
            throw ValueError(
                subject(path) + ": spacing " +
                numbersText({info.geometry.spacingMm.begin(), info.geometry.spacingMm.end()}) +
                " must be positive");

    Handle fcpl =
        check(H5Pcreate(H5P_FILE_CREATE), H5Pclose, subject(path), "cannot create file properties");
    Handle fapl = check(H5Pcreate(H5P_FILE_ACCESS), H5Pclose, subject(path),
                        "cannot create file access properties");
    // No time stamps (the root group included: a file creation list is a group creation list)
    // and a pinned format, so identical content gives identical bytes and any HDF5 >= 1.8 can
    // read the file.
    if (H5Pset_obj_track_times(fcpl.get(), false) < 0 ||
        H5Pset_libver_bounds(fapl.get(), H5F_LIBVER_V18, H5F_LIBVER_V18) < 0)
        ioFail(subject(path), "cannot set file properties");
    mFile = Handle(H5Fcreate(path.c_str(), H5F_ACC_TRUNC, fcpl.get(), fapl.get()), H5Fclose);
    if (!mFile.valid()) ioFail(subject(path), "cannot create the file");

    const std::array<hsize_t, 3> shape = {static_cast<hsize_t>(d.z), static_cast<hsize_t>(d.y),
                                          static_cast<hsize_t>(d.x)};
    const std::size_t sampleBytes = scalarSize(info.type);
    const std::array<hsize_t, 3> chunk = chooseWriteChunk(d, sampleBytes);
    Handle space = check(H5Screate_simple(3, shape.data(), nullptr), H5Sclose, mWho,
                         "cannot create the dataspace");
    Handle dcpl =
        check(H5Pcreate(H5P_DATASET_CREATE), H5Pclose, mWho, "cannot create dataset properties");
    // Early allocation fixes every chunk's file address at creation, in chunk order, so the
    // file does not depend on how the caller cut the volume into slabs; with no fill written,
    // creation costs no I/O. Every sample is written before close() succeeds.
    if (H5Pset_chunk(dcpl.get(), 3, chunk.data()) < 0 ||
        H5Pset_alloc_time(dcpl.get(), H5D_ALLOC_TIME_EARLY) < 0 ||
        H5Pset_fill_time(dcpl.get(), H5D_FILL_TIME_NEVER) < 0 ||
        H5Pset_obj_track_times(dcpl.get(), false) < 0)
        ioFail(mWho, "cannot set the dataset layout");
    Handle dapl = check(H5Pcreate(H5P_DATASET_ACCESS), H5Pclose, mWho,
                        "cannot create dataset access properties");
    // One chunk layer plus slack (see chooseWriteChunk); w0 = 1 evicts fully written chunks
    // first, so a layer's chunks leave the cache (and reach the file) only once complete.
    ChunkCache cache = chunkCacheFor(shape, chunk, sampleBytes, 1);
    cache.bytes = std::min(kMaxChunkCacheBytes, cache.bytes + cache.bytes / 4);
    if (H5Pset_chunk_cache(dapl.get(), cache.slots, cache.bytes, 1.0) < 0)
        ioFail(mWho, "cannot set the chunk cache");
    mData = check(H5Dcreate2(mFile.get(), kWriterDataset, fileType(info.type), space.get(),
                             H5P_DEFAULT, dcpl.get(), dapl.get()),
                  H5Dclose, mWho, "cannot create the dataset");
    writeAttributes();
}

void Hdf5VolumeWriter::writeAttributes() {
    const hid_t ds = mData.get();
    const Vec3d& s = mInfo.geometry.spacingMm;
    const Vec3d& o = mInfo.geometry.originMm;
    writeNumberAttribute(ds, mWho, kSpacingXyzMm, {s[0], s[1], s[2]}, false);
    writeNumberAttribute(ds, mWho, kOriginXyzMm, {o[0], o[1], o[2]}, false);
    // The same spacing in Fiji's convention, so Fiji and ilastik show the right aspect ratio.
    writeNumberAttribute(ds, mWho, kElementSizeZyxUm, {s[2] * 1000.0, s[1] * 1000.0, s[0] * 1000.0},
                         false);
    if (!mInfo.geometry.axisAligned()) {
        std::vector<double> d;
        for (const Vec3d& u : mInfo.geometry.directions) d.insert(d.end(), u.begin(), u.end());
        writeNumberAttribute(ds, mWho, kDirections, d, false);
    }
    if (mInfo.isovalueHint) writeNumberAttribute(ds, mWho, kIsovalue, {*mInfo.isovalueHint}, true);
    for (const auto& [key, value] : mInfo.keyValues)
        if (!key.empty() && !isReservedAttribute(key)) writeStringAttribute(ds, mWho, key, value);
}

// Closes without the completeness check: a writer abandoned mid-volume leaves a partial file
// for its caller to remove (writer.hpp).
Hdf5VolumeWriter::~Hdf5VolumeWriter() {
    mData.reset();
    mFile.reset();
}

void Hdf5VolumeWriter::writeSlab(Index z0, Index z1, const void* data) {
    silenceHdf5();
    if (mClosed) throw ValueError(mWho + ": writeSlab after close()");
    const Index3 d = mInfo.geometry.dims;
    const std::string slab =
        "slab of planes [" + std::to_string(z0) + ", " + std::to_string(z1) + ")";
    if (z0 != mNextZ)
        throw ValueError(mWho + ": " + slab + " is out of order; the next plane is " +
                         std::to_string(mNextZ));
    if (z1 <= z0 || z1 > d.z)
        throw ValueError(mWho + ": " + slab +
                         " is empty or ends past the last plane (the volume has " +
                         std::to_string(d.z) + ")");
    if (!data) throw ValueError(mWho + ": null data for planes from " + std::to_string(z0));
    const std::array<hsize_t, 3> start = {static_cast<hsize_t>(z0), 0, 0};
    const std::array<hsize_t, 3> count = {static_cast<hsize_t>(z1 - z0), static_cast<hsize_t>(d.y),
                                          static_cast<hsize_t>(d.x)};
    Handle fileSpace = check(H5Dget_space(mData.get()), H5Sclose, mWho, "cannot get the dataspace");
    Handle memSpace = check(H5Screate_simple(3, count.data(), nullptr), H5Sclose, mWho,
                            "cannot create a memory dataspace");
    if (H5Sselect_hyperslab(fileSpace.get(), H5S_SELECT_SET, start.data(), nullptr, count.data(),
                            nullptr) < 0)
        ioFail(mWho, "cannot select planes from " + std::to_string(z0));
    if (H5Dwrite(mData.get(), nativeType(mInfo.type), memSpace.get(), fileSpace.get(), H5P_DEFAULT,
                 data) < 0)
        ioFail(mWho,
               "cannot write planes [" + std::to_string(z0) + ", " + std::to_string(z1) + ")");
    mNextZ = z1;
}

void Hdf5VolumeWriter::close() {
    if (mClosed) return;
    silenceHdf5();
    mClosed = true;
    // Close everything even after a failure, then report the first problem.
    const bool dataOk = mData.close();
    const bool fileOk = mFile.close();
    if (!dataOk) ioFail(mWho, "cannot flush the dataset");
    if (!fileOk) ioFail(subject(mPath), "cannot close the file");
    if (mNextZ != mInfo.geometry.dims.z)
        throw ValueError(mWho + ": closed after " + std::to_string(mNextZ) + " of " +
                         std::to_string(mInfo.geometry.dims.z) + " planes; the file is incomplete");
}

/// libhdf5 1.10 can crash on a malformed file: fuzzing finds inputs that make its group and
/// heap code read through a null pointer. Each file (by path, inode, size and modification
/// time) is therefore opened first in a child process, which reads its structure and the
/// samples at two corners; a child killed by a signal, or still busy after a minute, becomes
/// a FormatError here instead of a crash or a hang of the tool. Cost: one fork per file.
void openInAChildFirst(const std::string& path, const std::string& dataset) {
    struct stat st {};
    if (::stat(path.c_str(), &st) != 0) return;  // the reader itself reports it
    const std::string key = path + "\n" + dataset + "\n" + std::to_string(st.st_ino) + "\n" +
                            std::to_string(st.st_size) + "\n" + std::to_string(st.st_mtim.tv_sec) +
                            "." + std::to_string(st.st_mtim.tv_nsec);
    static std::mutex mutex;
    static std::set<std::string> safe;
    const std::lock_guard<std::mutex> lock(mutex);
    if (safe.count(key)) return;
    std::fflush(nullptr);
    const pid_t pid = ::fork();
    if (pid < 0) return;  // no child to spare: open directly
    if (pid == 0) {
        // A crash must end the child by its signal, whatever handlers the process installed
        // (a sanitizer's or a fuzzer's would report it and exit instead).
        for (const int sig : {SIGSEGV, SIGBUS, SIGFPE, SIGILL, SIGABRT}) ::signal(sig, SIG_DFL);
        try {
            Hdf5VolumeReader r(path, dataset);
            const Index3 n = r.info().geometry.dims;
            std::array<std::byte, 8> sample{};
            r.readBox({{0, 0, 0}, {1, 1, 1}}, sample.data());
            r.readBox({{n.x - 1, n.y - 1, n.z - 1}, n}, sample.data());
        } catch (...) {  // a clean error: the parent meets it again and reports it
        }
        std::_Exit(0);
    }
    int status = 0;
    for (int waited = 0; ::waitpid(pid, &status, WNOHANG) == 0; ++waited) {
        if (waited == 60000) {
            ::kill(pid, SIGKILL);
            ::waitpid(pid, &status, 0);
            formatFail(subject(path), "the HDF5 library did not finish reading the file's structure in "
                                      "60 s; the file is malformed");
        }
        ::usleep(1000);
    }
    // The child exits 0 whenever the reader returned or threw: anything else is a crash.
    if (WIFSIGNALED(status) || !WIFEXITED(status) || WEXITSTATUS(status) != 0)
        formatFail(subject(path), "the HDF5 library crashed reading the file's structure (" +
                                      (WIFSIGNALED(status) ? "signal " + std::to_string(WTERMSIG(status))
                                                           : "exit status " + std::to_string(WEXITSTATUS(status))) +
                                      "); the file is malformed");
    safe.insert(key);
}

}  // namespace

std::unique_ptr<VolumeReader> openHdf5Volume(const std::string& path, const std::string& dataset) {
    openInAChildFirst(path, dataset);
    return std::make_unique<Hdf5VolumeReader>(path, dataset);
}

std::unique_ptr<VolumeWriter> createHdf5Writer(const std::string& path, const VolumeInfo& info) {
    return std::make_unique<Hdf5VolumeWriter>(path, info);
}

}  // namespace sharpct::io
