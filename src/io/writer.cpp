// Slab writers: the output format from a path or a name, createVolumeWriter, the NRRD and raw
// writers (the MetaImage writer sits with its reader in metaimage.cpp), the layout they share
// (detail/file_writers.hpp), and convertVolume.
#include "sharpct/io/writer.hpp"
#include "sharpct/io/output_set.hpp"

#include "sharpct/detail/bytes.hpp"
#include "sharpct/detail/file_writers.hpp"
#include "sharpct/detail/nrrd_internal.hpp"
#include "sharpct/detail/text.hpp"
#include "sharpct/detail/zstream.hpp"
#include "sharpct/error.hpp"
#include "sharpct/io/formats.hpp"

#include <unistd.h>

#include <algorithm>
#include <cctype>
#include <atomic>
#include <cerrno>
#include <cmath>
#include <cstring>
#include <fstream>
#include <new>
#include <system_error>
#include <vector>

namespace fs = std::filesystem;

namespace sharpct {

namespace detail {

namespace {

class StreamWriter final : public io::VolumeWriter {
public:
    StreamWriter(const io::VolumeInfo& info, StreamWriterSpec spec)
        : mSpec(std::move(spec)), mDims(info.geometry.dims), mSize(scalarSize(info.type)) {
        mOut.open(mSpec.dataFile, std::ios::binary | std::ios::trunc);
        if (!mOut) ioError(mSpec.dataFile, "cannot create: " + errnoText());
        mOut.write(mSpec.prefix.data(), static_cast<std::streamsize>(mSpec.prefix.size()));
        check(mSpec.dataFile);
        if (mSpec.gzip)
            mDeflater = std::make_unique<Deflater>(mSpec.dataFile.string(), mOut, ZFormat::Gzip,
                                                   6);
    }

    void writeSlab(Index z0, Index z1, const void* data) override {
        if (mClosed) throw ValueError(mSpec.dataFile.string() + ": writeSlab after close()");
        if (z0 != mNextZ || z1 <= z0 || z1 > mDims.z)
            throw ValueError(mSpec.dataFile.string() + ": slab [" + std::to_string(z0) + ", " +
                             std::to_string(z1) + ") out of order: expected planes from " +
                             std::to_string(mNextZ) + " up to at most " +
                             std::to_string(mDims.z));
        const std::size_t bytes =
            static_cast<std::size_t>((z1 - z0) * mDims.x * mDims.y) * mSize;
        const auto* p = static_cast<const std::byte*>(data);
        if (mSize == 1 || hostIsLittleEndian()) {
            put(p, bytes);
        } else {
            // Big-endian host: the files are little-endian; swap through a small buffer.
            constexpr std::size_t kChunk = std::size_t{1} << 18;
            std::vector<std::byte> buf(kChunk - kChunk % mSize);
            for (std::size_t done = 0; done < bytes; done += buf.size()) {
                const std::size_t n = std::min(buf.size(), bytes - done);
                std::memcpy(buf.data(), p + done, n);
                swapBytes(buf.data(), n / mSize, mSize);
                put(buf.data(), n);
            }
        }
        mNextZ = z1;
    }

    void close() override {
        if (mClosed) return;
        if (mNextZ != mDims.z)
            throw ValueError(mSpec.dataFile.string() + ": close() after " +
                             std::to_string(mNextZ) + " of " + std::to_string(mDims.z) +
                             " planes");
        if (mDeflater) mDeflater->finish();
        mOut.close();
        check(mSpec.dataFile);
        if (!mSpec.headerFile.empty()) {
            std::ofstream h(mSpec.headerFile, std::ios::binary | std::ios::trunc);
            if (!h) ioError(mSpec.headerFile, "cannot create: " + errnoText());
            h.write(mSpec.headerText.data(),
                    static_cast<std::streamsize>(mSpec.headerText.size()));
            h.close();
            if (!h) ioError(mSpec.headerFile, "write failed: " + errnoText());
        }
        mClosed = true;
    }

private:
    static std::string errnoText() { return std::generic_category().message(errno); }
    [[noreturn]] static void ioError(const fs::path& f, const std::string& what) {
        throw IoError(io::publicPath(f).string() + ": " + what);
    }
    void check(const fs::path& f) {
        if (!mOut) ioError(f, "write failed: " + errnoText());
    }
    void put(const std::byte* p, std::size_t n) {
        if (mDeflater) {
            mDeflater->write(p, n);
            return;
        }
        mOut.write(reinterpret_cast<const char*>(p), static_cast<std::streamsize>(n));
        check(mSpec.dataFile);
    }

    StreamWriterSpec mSpec;
    Index3 mDims;
    std::size_t mSize;
    std::ofstream mOut;
    std::unique_ptr<Deflater> mDeflater;
    Index mNextZ = 0;
    bool mClosed = false;
};

}  // namespace

std::unique_ptr<io::VolumeWriter> makeStreamWriter(const io::VolumeInfo& info,
                                                   StreamWriterSpec spec) {
    return std::make_unique<StreamWriter>(info, std::move(spec));
}

void checkWritableInfo(const std::string& path, const io::VolumeInfo& info) {
    const GridGeometry& g = info.geometry;
    if (g.dims.x <= 0 || g.dims.y <= 0 || g.dims.z <= 0)
        throw ValueError(path + ": cannot write a volume of dimensions " +
                         std::to_string(g.dims.x) + "x" + std::to_string(g.dims.y) + "x" +
                         std::to_string(g.dims.z) + " (expected positive sizes)");
    for (int d = 0; d < 3; ++d) {
        if (!std::isfinite(g.spacingMm[d]) || !(g.spacingMm[d] > 0.0))
            throw ValueError(path + ": spacing must be positive and finite, found " +
                             formatDouble(g.spacingMm[d]) + " on axis " + std::to_string(d));
        if (!std::isfinite(g.originMm[d]))
            throw ValueError(path + ": origin must be finite, found " +
                             formatDouble(g.originMm[d]) + " on axis " + std::to_string(d));
    }
    if (info.isovalueHint && !std::isfinite(*info.isovalueHint))
        throw ValueError(path + ": isovalue hint must be finite");
}

}  // namespace detail

namespace io {

namespace {

std::string lowerExtension(const std::string& path) {
    return detail::toLower(fs::path(path).extension().string());
}

detail::NrrdHeaderSpec nrrdSpec(const VolumeInfo& info, bool gzip) {
    for (const auto& [key, value] : info.keyValues) detail::checkNrrdKeyValue(key, value);
    detail::NrrdHeaderSpec spec;
    spec.geometry = info.geometry;
    spec.type = info.type;
    spec.keyValues = info.keyValues;
    spec.isovalue = info.isovalueHint;
    spec.gzip = gzip;
    return spec;
}

// A temporary folder beside the output: the writer creates its files there under their final
// names (so sidecar headers name the right data file), and they are renamed into place only
// when the whole volume has been written.
fs::path makeTemporaryFolder(const fs::path& dir, const std::string& name) {
    static std::atomic<unsigned> counter{0};
    for (int attempt = 0; attempt < 100; ++attempt) {
        const fs::path tmp = dir / (io::kTemporaryFolderPrefix + std::to_string(::getpid()) + "-" +
                                    std::to_string(counter++) + "-" + name);
        std::error_code ec;
        if (fs::create_directory(tmp, ec)) return tmp;
        if (ec) throw IoError(tmp.string() + ": cannot create a temporary folder: " +
                              ec.message());
    }
    throw IoError(dir.string() + ": cannot create a temporary folder for " + name);
}

}  // namespace

VolumeFormat formatFromPath(const std::string& path) {
    const std::string ext = lowerExtension(path);
    if (ext == ".nrrd") return VolumeFormat::Nrrd;
    if (ext == ".raw") return VolumeFormat::Raw;
    if (ext == ".mha" || ext == ".mhd") return VolumeFormat::MetaImage;
    if (ext == ".h5" || ext == ".hdf5") return VolumeFormat::Hdf5;
    if (ext == ".tif" || ext == ".tiff") return VolumeFormat::Tiff;
    throw ValueError(path + ": cannot tell the output format from the extension '" + ext +
                     "' (expected .nrrd, .raw, .mha, .mhd, .h5, .hdf5, .tif or .tiff)");
}

VolumeFormat formatFromName(const std::string& name) {
    const std::string n = detail::toLower(name);
    if (n == "nrrd") return VolumeFormat::Nrrd;
    if (n == "nrrd-gzip" || n == "nrrd-gz") return VolumeFormat::NrrdGzip;
    if (n == "raw") return VolumeFormat::Raw;
    if (n == "mha" || n == "mhd" || n == "metaimage") return VolumeFormat::MetaImage;
    if (n == "hdf5" || n == "h5") return VolumeFormat::Hdf5;
    if (n == "tiff" || n == "tif") return VolumeFormat::Tiff;
    throw ValueError("unknown volume format '" + name +
                     "' (expected nrrd, nrrd-gzip, raw, mha, hdf5 or tiff)");
}

std::unique_ptr<VolumeWriter> createNrrdWriter(const std::string& path, const VolumeInfo& info,
                                               bool gzip) {
    detail::checkWritableInfo(path, info);
    detail::StreamWriterSpec spec;
    spec.dataFile = path;
    spec.prefix = detail::nrrdHeaderText(nrrdSpec(info, gzip));
    spec.gzip = gzip;
    return detail::makeStreamWriter(info, std::move(spec));
}

std::unique_ptr<VolumeWriter> createRawWriter(const std::string& path, const VolumeInfo& info) {
    detail::checkWritableInfo(path, info);
    // The samples and a detached header <stem>.nhdr beside them; a path naming the header
    // puts the samples in <stem>.raw (never the header's own name).
    fs::path data(path);
    if (data.filename().empty()) throw ValueError(path + ": expected a file name");
    std::string ext = data.extension().string();
    for (char& c : ext) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
    fs::path header = fs::path(data).replace_extension(".nhdr");
    if (ext == ".nhdr") {
        header = data;
        data.replace_extension(".raw");
    }
    detail::NrrdHeaderSpec nrrd = nrrdSpec(info, false);
    nrrd.dataFile = data.filename().string();
    detail::StreamWriterSpec spec;
    spec.dataFile = data;
    spec.headerFile = header;
    spec.headerText = detail::nrrdHeaderText(nrrd);
    return detail::makeStreamWriter(info, std::move(spec));
}

std::unique_ptr<VolumeWriter> createVolumeWriter(const std::string& path, const VolumeInfo& info,
                                                 VolumeFormat format) {
    detail::checkWritableInfo(path, info);
    switch (format) {
        case VolumeFormat::Nrrd: return createNrrdWriter(path, info, false);
        case VolumeFormat::NrrdGzip: return createNrrdWriter(path, info, true);
        case VolumeFormat::Raw: return createRawWriter(path, info);
        case VolumeFormat::MetaImage: return createMetaImageWriter(path, info);
        case VolumeFormat::Hdf5: return createHdf5Writer(path, info);
        case VolumeFormat::Tiff: return createTiffWriter(path, info);
    }
    throw ValueError(path + ": unknown output format");
}

void writeVolume(const std::string& output, const VolumeInfo& info, VolumeFormat format,
                 const SlabSource& fill, Interrupter* interrupter, const SidecarWriter& sidecars) {
    const fs::path out(output);
    const std::string name = out.filename().string();
    if (name.empty() || name == "." || name == "..")
        throw ValueError(output + ": expected an output file name");
    const fs::path dir = out.has_parent_path() ? out.parent_path() : fs::path(".");
    std::error_code ec;
    if (!fs::is_directory(dir, ec))
        throw IoError(output + ": the output folder " + dir.string() + " does not exist");
    detail::checkWritableInfo(output, info);

    const fs::path tmp = makeTemporaryFolder(dir, name);
    try {
        std::unique_ptr<VolumeWriter> writer =
            createVolumeWriter((tmp / name).string(), info, format);
        const Index3 n = info.geometry.dims;
        const auto planeBytes = static_cast<std::uint64_t>(n.x * n.y) * scalarSize(info.type);
        constexpr std::uint64_t kSlabBytes = std::uint64_t{64} << 20;
        const Index planes =
            std::clamp<Index>(static_cast<Index>(kSlabBytes / planeBytes), 1, n.z);
        std::vector<std::byte> buf;
        try {
            buf.resize(static_cast<std::size_t>(planes * static_cast<Index>(planeBytes)));
        } catch (const std::bad_alloc&) {
            throw IoError(output + ": cannot allocate a slab of " +
                          std::to_string(planes * static_cast<Index>(planeBytes)) + " bytes");
        }
        for (Index z0 = 0; z0 < n.z; z0 += planes) {
            if (interrupter && interrupter->wasInterrupted(double(z0) / double(n.z)))
                throw Cancelled(output + ": stopped after " + std::to_string(z0) + " of " +
                                std::to_string(n.z) + " planes; nothing written");
            const Index z1 = std::min(n.z, z0 + planes);
            fill(z0, z1, buf.data());
            writer->writeSlab(z0, z1, buf.data());
        }
        writer->close();
        writer.reset();
        if (sidecars) sidecars(tmp);
        if (interrupter && interrupter->wasInterrupted(1.0))
            throw Cancelled(output + ": stopped before putting it in place; nothing written");

        // The volume's own file last: once it is in place, its sidecars are too.
        std::vector<fs::path> made;
        for (const fs::directory_entry& e : fs::directory_iterator(tmp)) made.push_back(e.path());
        std::stable_partition(made.begin(), made.end(),
                              [&](const fs::path& p) { return p.filename() != name; });
        for (const fs::path& p : made) {
            fs::rename(p, dir / p.filename(), ec);
            if (ec)
                throw IoError((dir / p.filename()).string() + ": cannot move the finished "
                                                              "output into place: " +
                              ec.message());
        }
        fs::remove(tmp, ec);
    } catch (...) {
        fs::remove_all(tmp, ec);
        throw;
    }
}

void convertVolume(const std::string& input, const std::string& output, VolumeFormat format,
                   const RawOptions& raw, const std::optional<Vec3d>& spacingMm,
                   const std::optional<Vec3d>& originMm, Interrupter* interrupter) {
    const std::unique_ptr<VolumeReader> reader = openVolume(input, raw, spacingMm, originMm);
    const Index3 n = reader->info().geometry.dims;
    writeVolume(output, reader->info(), format,
                [&](Index z0, Index z1, void* out) { reader->readBox({{0, 0, z0}, {n.x, n.y, z1}}, out); },
                interrupter);
}

}  // namespace io

}  // namespace sharpct
