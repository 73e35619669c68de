// openVolume (the choice of a format from a path), readWholeVolume, the NaN/Inf check, and the
// two sample layouts every sharpct-native format uses (detail/file_readers.hpp): uncompressed
// at an offset (pread per contiguous run) and one forward-only gzip/zlib stream.
#include "sharpct/io/reader.hpp"

#include "sharpct/detail/bytes.hpp"
#include "sharpct/detail/file_readers.hpp"
#include "sharpct/detail/zstream.hpp"
#include "sharpct/error.hpp"
#include "sharpct/io/formats.hpp"

#include <fcntl.h>
#include <unistd.h>

#include <algorithm>
#include <cctype>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <iostream>
#include <limits>
#include <mutex>
#include <new>
#include <set>
#include <system_error>
#include <type_traits>
#include <utility>
#include <vector>

namespace fs = std::filesystem;

namespace sharpct {

namespace io {

namespace {

std::string lowerExtension(const fs::path& p) {
    std::string ext = p.extension().string();
    for (char& c : ext) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
    return ext;
}

std::string boxText(const Box& b) {
    return "[" + std::to_string(b.lo.x) + "," + std::to_string(b.lo.y) + "," +
           std::to_string(b.lo.z) + ")-[" + std::to_string(b.hi.x) + "," +
           std::to_string(b.hi.y) + "," + std::to_string(b.hi.z) + ")";
}

template <class T>
void checkFiniteTyped(const Box& box, const void* data, const std::string& source) {
    if constexpr (std::is_floating_point_v<T>) {
        const auto* p = static_cast<const unsigned char*>(data);
        const auto n = static_cast<std::size_t>(box.count());
        // Fast scan: a sample is NaN or infinite exactly when its exponent bits are all set;
        // an or-reduction over the bit patterns vectorises. Only a hit pays for the search.
        using Bits = std::conditional_t<sizeof(T) == 4, std::uint32_t, std::uint64_t>;
        constexpr Bits kExponent = sizeof(T) == 4 ? Bits(0x7f800000u) : Bits(0x7ff0000000000000ull);
        Bits bad = 0;
        for (std::size_t e = 0; e < n; ++e) {
            Bits b;
            std::memcpy(&b, p + e * sizeof(T), sizeof(T));
            bad |= static_cast<Bits>((b & kExponent) == kExponent);
        }
        if (!bad) return;
        for (std::size_t e = 0; e < n; ++e) {
            T v;
            std::memcpy(&v, p + e * sizeof(T), sizeof(T));
            if (std::isfinite(v)) continue;
            const Index3 s = box.size();
            const auto i = static_cast<Index>(e);
            const Index x = box.lo.x + i % s.x;
            const Index y = box.lo.y + (i / s.x) % s.y;
            const Index z = box.lo.z + i / (s.x * s.y);
            throw FormatError(source + ": sample at voxel (" + std::to_string(x) + "," +
                              std::to_string(y) + "," + std::to_string(z) + ") is " +
                              (std::isnan(v) ? "NaN" : "infinite") + " (expected finite " +
                              scalarTypeName(scalarTypeOf<T>()) + " samples)");
        }
    }
}

// The message names the file where the samples live, and the header the user opened if that
// is another file (detached NRRD, .vgi, .mhd).
std::string dataSource(const fs::path& dataFile, const std::string& sourcePath) {
    if (sourcePath.empty() || fs::path(sourcePath) == dataFile) return dataFile.string();
    return dataFile.string() + " (data of " + sourcePath + ")";
}

void checkBoxInside(const VolumeInfo& info, const Box& box) {
    if (!info.geometry.vertexBox().contains(box))
        throw ValueError(info.sourcePath + ": box " + boxText(box) + " is not inside the grid " +
                         boxText(info.geometry.vertexBox()));
}

// ---------------------------------------------------------------------------------------------
// Uncompressed samples at an offset

class RawFileReader final : public VolumeReader {
public:
    RawFileReader(VolumeInfo info, const fs::path& dataFile, std::uint64_t dataStart,
                  bool bigEndian)
        : mFile(dataFile), mStart(dataStart), mBigEndian(bigEndian) {
        mInfo = std::move(info);
        mSource = dataSource(mFile, mInfo.sourcePath);
        mFd = ::open(mFile.c_str(), O_RDONLY | O_CLOEXEC);
        if (mFd < 0)
            throw IoError(mFile.string() + ": cannot open: " +
                          std::generic_category().message(errno));
    }
    ~RawFileReader() override { ::close(mFd); }
    RawFileReader(const RawFileReader&) = delete;
    RawFileReader& operator=(const RawFileReader&) = delete;

    void readBox(const Box& box, void* out) override {
        checkBoxInside(mInfo, box);
        if (box.empty()) return;
        const Index3 n = mInfo.geometry.dims;
        const auto size = static_cast<std::uint64_t>(scalarSize(mInfo.type));
        const auto rowBytes = static_cast<std::uint64_t>(box.hi.x - box.lo.x) * size;
        auto* dst = static_cast<std::byte*>(out);

        // Rows are merged into one read while they follow each other in the file: a box as
        // wide and deep as the grid is a single pread, a full-width box one per plane.
        std::uint64_t runStart = 0, runBytes = 0;
        for (Index z = box.lo.z; z < box.hi.z; ++z) {
            for (Index y = box.lo.y; y < box.hi.y; ++y) {
                const std::uint64_t at =
                    mStart + static_cast<std::uint64_t>(box.lo.x + n.x * (y + n.y * z)) * size;
                if (runBytes > 0 && at == runStart + runBytes) {
                    runBytes += rowBytes;
                    continue;
                }
                if (runBytes > 0) dst = readRun(dst, runStart, runBytes);
                runStart = at;
                runBytes = rowBytes;
            }
        }
        readRun(dst, runStart, runBytes);

        const auto count = static_cast<std::size_t>(box.count());
        detail::toHostOrder(static_cast<std::byte*>(out), count, static_cast<std::size_t>(size),
                            mBigEndian);
        checkSamples(box, out, mSource);
    }

private:
    std::byte* readRun(std::byte* dst, std::uint64_t offset, std::uint64_t bytes) {
        constexpr std::uint64_t kMaxRead = std::uint64_t{1} << 30;
        while (bytes > 0) {
            const auto want = static_cast<std::size_t>(std::min(bytes, kMaxRead));
            const ssize_t got = ::pread(mFd, dst, want, static_cast<off_t>(offset));
            if (got < 0) {
                if (errno == EINTR) continue;
                throw IoError(mFile.string() + ": read failed at byte " + std::to_string(offset) +
                              ": " + std::generic_category().message(errno));
            }
            if (got == 0)
                throw FormatError(mFile.string() + ": unexpected end of file at byte " +
                                  std::to_string(offset) +
                                  " (was the file truncated after it was opened?)");
            const auto g = static_cast<std::uint64_t>(got);
            mBytesRead += g;
            dst += g;
            offset += g;
            bytes -= g;
        }
        return dst;
    }

    fs::path mFile;
    std::string mSource;
    std::uint64_t mStart;
    bool mBigEndian;
    int mFd = -1;
};

// ---------------------------------------------------------------------------------------------
// One compressed stream, read forward

class InflatingReader final : public VolumeReader {
public:
    InflatingReader(VolumeInfo info, const fs::path& dataFile, std::uint64_t streamStart,
                    std::uint64_t skipBytes, detail::ZFormat format, bool bigEndian)
        : mFile(dataFile), mStreamStart(streamStart), mFormat(format), mBigEndian(bigEndian),
          mSkipBytes(skipBytes),
          mDataBytes(detail::volumeBytes(dataFile, info.geometry.dims, info.type)) {
        mSource = dataSource(mFile, info.sourcePath);
        checkStreamCanHold();
        restart();
        mInfo = std::move(info);
        const Index3 n = mInfo.geometry.dims;
        mPlaneBytes = static_cast<std::size_t>(n.x * n.y) * scalarSize(mInfo.type);
        mCapacity = std::min<Index>(n.z, kMaxBackPlanes);
    }

    /// A header that promises more data than its stream can hold is refused at open.
    void checkStreamCanHold() const {
        const std::uint64_t fileBytes = detail::fileSizeOf(mFile);
        detail::checkInflatedSize(mSource, fileBytes > mStreamStart ? fileBytes - mStreamStart : 0,
                                  mDataBytes + mSkipBytes);
    }

    void readBox(const Box& box, void* out) override {
        checkBoxInside(mInfo, box);
        if (box.empty()) return;
        if (!mError.empty()) throw FormatError(mError);
        // Further back than the ring holds: inflate again from the top (a second pass over the
        // file, as the statistics pass needs; correct, at the cost of decompressing again).
        if (box.lo.z < std::max<Index>(0, mNextZ - mCapacity)) restart();
        if (mRing.empty()) {
            try {
                mRing.resize(static_cast<std::size_t>(mCapacity) * mPlaneBytes);
            } catch (const std::bad_alloc&) {
                throw IoError(mSource + ": cannot allocate " +
                              std::to_string(static_cast<std::uint64_t>(mCapacity) *
                                             mPlaneBytes) +
                              " bytes for the planes of the decompressed stream");
            }
        }

        const Index3 n = mInfo.geometry.dims;
        const std::size_t size = scalarSize(mInfo.type);
        const auto rowBytes = static_cast<std::size_t>(box.hi.x - box.lo.x) * size;
        auto* dst = static_cast<std::byte*>(out);
        for (Index z = box.lo.z; z < box.hi.z; ++z) {
            if (mNextZ <= z) inflateThrough(z);
            const std::byte* plane = slot(z);
            for (Index y = box.lo.y; y < box.hi.y; ++y, dst += rowBytes)
                std::memcpy(dst, plane + static_cast<std::size_t>(box.lo.x + n.x * y) * size,
                            rowBytes);
        }
        checkSamples(box, out, mSource);
    }

private:
    void restart() {
        mInflater.reset();
        mIn = std::make_unique<std::ifstream>(mFile, std::ios::binary);
        if (!*mIn)
            throw IoError(mFile.string() + ": cannot open: " +
                          std::generic_category().message(errno));
        mIn->seekg(static_cast<std::streamoff>(mStreamStart));
        mInflater = std::make_unique<detail::Inflater>(mFile.string(), *mIn, mFormat,
                                                       mSkipBytes + mDataBytes);
        mNextZ = 0;
        mBytesBefore = mBytesRead;
    }

    std::byte* slot(Index z) {
        return mRing.data() + static_cast<std::size_t>(z % mCapacity) * mPlaneBytes;
    }

    std::string streamName() const { return detail::zFormatName(mFormat); }

    std::uint64_t dataOut() const { return mInflater->totalOut() - mSkipBytes; }

    // A broken stream stays broken: later requests get the same error instead of planes that
    // a failed check (surplus data, bad checksum) has already discredited.
    void inflateThrough(Index z) {
        try {
            while (mNextZ <= z) inflateNextPlane();
        } catch (const FormatError& e) {
            mError = e.what();
            mBytesRead = mBytesBefore + mInflater->bytesIn();
            throw;
        }
        mBytesRead = mBytesBefore + mInflater->bytesIn();
    }

    void inflateNextPlane() {
        if (mNextZ == 0 && mSkipBytes > 0) skipLeadingBytes();
        std::byte* dst = slot(mNextZ);
        const std::uint64_t got = mInflater->read(dst, mPlaneBytes);
        if (got < mPlaneBytes) {
            const std::string where = " in plane " + std::to_string(mNextZ) + " of " +
                                      std::to_string(mInfo.geometry.dims.z) + ": header says " +
                                      std::to_string(mDataBytes) +
                                      " bytes of data, stream holds " +
                                      std::to_string(dataOut());
            if (mInflater->truncated())
                throw FormatError(mSource + ": " + streamName() +
                                  " stream ends early (truncated file?)" + where +
                                  " before the file ends");
            throw FormatError(mSource + ": " + streamName() + " stream ends early" + where);
        }
        detail::toHostOrder(dst, mPlaneBytes / scalarSize(mInfo.type), scalarSize(mInfo.type),
                            mBigEndian);
        ++mNextZ;
        if (mNextZ == mInfo.geometry.dims.z) checkStreamEnd();
    }

    void skipLeadingBytes() {
        std::vector<std::byte> scratch(std::size_t{1} << 16);
        std::uint64_t skipped = 0;
        while (skipped < mSkipBytes) {
            const std::uint64_t want = std::min<std::uint64_t>(mSkipBytes - skipped,
                                                               scratch.size());
            const std::uint64_t got = mInflater->read(scratch.data(), want);
            skipped += got;
            if (got < want)
                throw FormatError(mSource + ": " + streamName() + " stream ends early: byte skip " +
                                  std::to_string(mSkipBytes) + " but the stream holds only " +
                                  std::to_string(skipped) + " bytes");
        }
    }

    // Reading on past the last plane is what verifies the checksum, and it catches headers
    // that announce less data than the stream holds.
    void checkStreamEnd() {
        std::vector<std::byte> scratch(std::size_t{1} << 16);
        std::uint64_t extra = 0;
        for (;;) {
            const std::uint64_t got = mInflater->read(scratch.data(), scratch.size());
            extra += got;
            if (got < scratch.size()) break;
        }
        if (mInflater->truncated())
            throw FormatError(mSource + ": " + streamName() +
                              " stream ends early (truncated file?): all " +
                              std::to_string(mDataBytes) +
                              " bytes of data are there but the end of the stream is missing");
        if (extra > 0)
            throw FormatError(mSource + ": header says " + std::to_string(mDataBytes) +
                              " bytes of data, " + streamName() + " stream holds " +
                              std::to_string(mDataBytes + extra) +
                              " (do the sizes or type in the header match the data?)");
    }

    fs::path mFile;
    std::string mSource;
    std::uint64_t mStreamStart;
    std::unique_ptr<std::ifstream> mIn;  // outlives mInflater, which reads from it
    detail::ZFormat mFormat;
    bool mBigEndian;
    std::uint64_t mSkipBytes;
    std::uint64_t mDataBytes;
    std::unique_ptr<detail::Inflater> mInflater;
    std::uint64_t mBytesBefore = 0;  // compressed bytes read by earlier passes
    std::size_t mPlaneBytes = 0;
    Index mCapacity = 1;
    Index mNextZ = 0;  // planes [max(0, mNextZ - mCapacity), mNextZ) are in the ring
    std::vector<std::byte> mRing;
    std::string mError;  // the first stream error, repeated for every later request
};

// "file.h5:/group/dataset" -> ("file.h5", "/group/dataset"); anything else -> (spec, "").
std::pair<std::string, std::string> splitHdf5Spec(const std::string& spec) {
    for (std::size_t colon = spec.find(':'); colon != std::string::npos;
         colon = spec.find(':', colon + 1)) {
        const std::string ext = lowerExtension(spec.substr(0, colon));
        if (ext == ".h5" || ext == ".hdf5") return {spec.substr(0, colon), spec.substr(colon + 1)};
    }
    return {spec, std::string()};
}

const char* const kSupportedFormats =
    "supported: .nrrd/.nhdr (NRRD), .mha/.mhd (MetaImage), .h5/.hdf5[:/dataset] (HDF5), .vgi "
    "(Volume Graphics), a folder or glob of .tif/.tiff slices (TIFF stack), or any file with "
    "--raw-dims/--raw-type (raw)";

}  // namespace

void VolumeReader::checkSamples(const Box& box, const void* data, const std::string& source) const {
    if (mCheckSamples) checkFiniteSamples(box, data, mInfo.type, source);
}

void checkFiniteSamples(const Box& box, const void* data, ScalarType type,
                        const std::string& source) {
    if (type != ScalarType::Float32 && type != ScalarType::Float64) return;
    visitScalarType(type, [&](auto tag) {
        checkFiniteTyped<decltype(tag)>(box, data, source);
        return 0;
    });
}

void checkGeometry(const VolumeInfo& info) {
    const GridGeometry& g = info.geometry;
    for (int d = 0; d < 3; ++d) {
        const double s = g.spacingMm[static_cast<std::size_t>(d)];
        if (!(std::isfinite(s) && s >= kMinSpacingMm && s <= kMaxSpacingMm))
        {
            char text[32];
            std::snprintf(text, sizeof text, "%g", s);
            throw FormatError(info.sourcePath + ": spacing of axis " + std::to_string(d) + " is " +
                              text + " mm (expected a finite spacing in 1e-9 .. 1e9 mm)");
        }
        if (!std::isfinite(g.originMm[static_cast<std::size_t>(d)]))
            throw FormatError(info.sourcePath + ": origin of axis " + std::to_string(d) + " is not finite");
    }
}

namespace {

std::unique_ptr<VolumeReader> openByFormat(const std::string& spec, const RawOptions& raw);

}  // namespace

void checkDirections(const GridGeometry& geometry, const std::string& source,
                     const std::string& what) {
    const auto& d = geometry.directions;
    const auto dot = [&d](int a, int b) {
        return d[a][0] * d[b][0] + d[a][1] * d[b][1] + d[a][2] * d[b][2];
    };
    for (int a = 0; a < 3; ++a) {
        const double len = std::sqrt(dot(a, a));
        if (!(std::abs(len - 1.0) <= 1e-6)) {
            char text[32];
            std::snprintf(text, sizeof text, "%g", len);
            throw FormatError(source + ": " + what + ": the direction of axis " +
                              std::to_string(a) + " has length " + text +
                              " (expected a unit vector)");
        }
    }
    for (int a = 0; a < 3; ++a)
        for (int b = a + 1; b < 3; ++b)
            if (!(std::abs(dot(a, b)) <= 1e-4)) {
                constexpr double kDegPerRad = 180.0 / 3.14159265358979323846;
                char text[32];
                std::snprintf(text, sizeof text, "%.3f",
                              std::acos(std::clamp(dot(a, b), -1.0, 1.0)) * kDegPerRad);
                throw FormatError(source + ": " + what + " are not at right angles: axes " +
                                  std::to_string(a) + " and " + std::to_string(b) + " meet at " +
                                  text + " degrees (sharpct needs a rotation or a flip, not a "
                                  "shear or a degenerate matrix)");
            }
}

std::unique_ptr<VolumeReader> openVolume(const std::string& spec, const RawOptions& raw,
                                         const std::optional<Vec3d>& spacingMm,
                                         const std::optional<Vec3d>& originMm) {
    std::unique_ptr<VolumeReader> reader;
    {
        const detail::SpacingGiven quiet(spacingMm.has_value());
        reader = openByFormat(spec, raw);
    }
    if (spacingMm) reader->overrideSpacing(*spacingMm);
    if (originMm) reader->overrideOrigin(*originMm);
    checkGeometry(reader->info());
    checkDirections(reader->info().geometry, reader->info().sourcePath);
    return reader;
}

namespace {

std::unique_ptr<VolumeReader> openByFormat(const std::string& spec, const RawOptions& raw) {
    if (spec.empty()) throw ValueError("no input volume given");
    // An explicit raw description wins over the extension: it is how a user reads a file
    // whose header sharpct does not understand.
    if (raw.given()) return openRawVolume(spec, raw);

    const bool glob = spec.find_first_of("*?") != std::string::npos;
    std::error_code ec;
    if (glob || fs::is_directory(spec, ec)) return openTiffStack(spec);

    const auto [file, dataset] = splitHdf5Spec(spec);
    const std::string ext = lowerExtension(file);
    if (ext == ".tif" || ext == ".tiff") return openTiffStack(spec);
    if (!fs::exists(file, ec)) throw IoError(file + ": no such file");
    // Opening a FIFO would wait for a writer forever; a device has no size to check.
    if (!fs::is_regular_file(file, ec))
        throw IoError(file + ": not a regular file (a FIFO, device or socket cannot be read as a volume)");
    if (ext == ".h5" || ext == ".hdf5") return openHdf5Volume(file, dataset);
    if (ext == ".nrrd" || ext == ".nhdr") return openNrrdVolume(file);
    if (ext == ".mha" || ext == ".mhd") return openMetaImage(file);
    if (ext == ".vgi") return openVgiVolume(file);
    if (ext == ".raw") {
        // What the raw writer makes: the samples plus a detached NRRD header <stem>.nhdr.
        const fs::path nhdr = fs::path(file).replace_extension(".nhdr");
        if (fs::is_regular_file(nhdr, ec)) return openNrrdVolume(nhdr.string());
        throw FormatError(file + ": a raw file needs --raw-dims and --raw-type (or a detached "
                                 "NRRD header " + nhdr.filename().string() + " beside it)");
    }
    throw FormatError(file + ": unknown volume format '" + ext + "' (" + kSupportedFormats + ")");
}

}  // namespace

Volume readWholeVolume(VolumeReader& reader) {
    const VolumeInfo& info = reader.info();
    Volume volume;
    try {
        volume = Volume(info.geometry, info.type);
    } catch (const std::bad_alloc&) {
        throw IoError(info.sourcePath + ": cannot allocate " +
                      std::to_string(static_cast<std::uint64_t>(info.geometry.vertexCount()) *
                                     scalarSize(info.type)) +
                      " bytes for the volume");
    }
    reader.readBox(info.geometry.vertexBox(), volume.bytes());
    volume.sourcePath = info.sourcePath;
    volume.isovalueHint = info.isovalueHint;
    volume.keyValues = info.keyValues;
    return volume;
}

}  // namespace io

// ---------------------------------------------------------------------------------------------
// detail/file_readers.hpp

namespace detail {

std::unique_ptr<io::VolumeReader> makeRawFileReader(io::VolumeInfo info, const fs::path& dataFile,
                                                    std::uint64_t dataStart, bool bigEndian) {
    return std::make_unique<io::RawFileReader>(std::move(info), dataFile, dataStart, bigEndian);
}

std::unique_ptr<io::VolumeReader> makeInflatingReader(io::VolumeInfo info,
                                                      const fs::path& dataFile,
                                                      std::uint64_t streamStart,
                                                      std::uint64_t skipBytes, ZFormat format,
                                                      bool bigEndian) {
    return std::make_unique<io::InflatingReader>(std::move(info), dataFile, streamStart,
                                                 skipBytes, format, bigEndian);
}

std::uint64_t fileSizeOf(const fs::path& file) {
    std::error_code ec;
    const std::uintmax_t n = fs::file_size(file, ec);
    if (ec) throw IoError(file.string() + ": cannot determine the file size: " + ec.message());
    return static_cast<std::uint64_t>(n);
}

void requireFile(const fs::path& file, const std::string& context) {
    std::error_code ec;
    const fs::file_status st = fs::status(file, ec);
    const std::string suffix = context.empty() ? std::string() : " (" + context + ")";
    if (!fs::exists(st)) throw IoError(file.string() + ": no such file" + suffix);
    if (fs::is_directory(st))
        throw IoError(file.string() + ": is a directory, expected a file" + suffix);
}

void checkExactDataSize(const fs::path& file, std::uint64_t dataStart, std::uint64_t dataBytes,
                        const std::string& describer) {
    const std::uint64_t size = fileSizeOf(file);
    const std::uint64_t needs = dataStart + dataBytes;
    const std::string parts = " (" + std::to_string(dataStart) + " before the data + " +
                              std::to_string(dataBytes) + " of data)";
    if (size < needs)
        throw FormatError(file.string() + ": truncated: needs " + std::to_string(needs) +
                          " bytes" + parts + ", file has " + std::to_string(size) + " bytes");
    if (size > needs)
        throw FormatError(file.string() + ": file has " + std::to_string(size) + " bytes, " +
                          describer + " " + std::to_string(needs) + parts +
                          "; are the sizes, the type or the offset wrong?");
}

namespace {
thread_local bool tSpacingGiven = false;
}

SpacingGiven::SpacingGiven(bool given) : mBefore(tSpacingGiven) { tSpacingGiven = tSpacingGiven || given; }
SpacingGiven::~SpacingGiven() { tSpacingGiven = mBefore; }

void warn(const std::string& message) {
    if (tSpacingGiven && message.find("spacing") != std::string::npos) return;
    static std::mutex mutex;
    static std::set<std::string> said;
    const std::lock_guard<std::mutex> lock(mutex);
    if (said.insert(message).second) std::cerr << "warning: " << message << '\n';
}

std::uint64_t volumeBytes(const fs::path& file, const Index3& dims, ScalarType type) {
    std::uint64_t n = scalarSize(type);
    for (int d = 0; d < 3; ++d) {
        const auto u = static_cast<std::uint64_t>(dims[d]);
        if (dims[d] <= 0)
            throw FormatError(file.string() + ": sizes must be positive, found " +
                              std::to_string(dims[d]));
        if (n > static_cast<std::uint64_t>(std::numeric_limits<std::int64_t>::max()) / u)
            throw FormatError(file.string() + ": sizes describe more data than can be addressed");
        n *= u;
    }
    return n;
}

}  // namespace detail

}  // namespace sharpct
