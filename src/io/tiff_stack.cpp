// Stacks of 2-D TIFF slices (libtiff): a brick-level reader and a plane-by-plane writer.
//
// What a stack is (openTiffStack):
// - a folder: every regular *.tif / *.tiff file in it (any letter case; names starting with
//   '.' are skipped, e.g. macOS "._slice.tif" resource files), one slice per z;
// - a glob(3) pattern ("scan/slice_*.tif"): every regular file it matches, one slice per z;
// - a single TIFF file: its pages (IFDs) are the slices, as in ImageJ/Fiji stacks.
// Slices are ordered by the natural order of their paths: digit runs compare as numbers, so
// slice_2 comes before slice_10 whether or not the numbers are zero-padded.
//
// Slices must be grayscale (1 sample per pixel) with 8/16/32-bit integer (unsigned, or signed
// via SampleFormat INT) or 32/64-bit float samples; strips or tiles; any compression libtiff
// decodes. Every slice must match the first in size and sample type. A slice is opened only
// when a box needs it, and checked against the first then, so that opening a stack of
// thousands of slices costs one file, not thousands.
//
// Geometry: TIFF itself has no z spacing or origin. They come from the first slice's
// ImageDescription (ImageJ's keys, or the exact ones our writer adds: see parseDescription),
// x and y otherwise from XResolution/YResolution when ResolutionUnit is centimetre; what is
// missing is 1 mm with a warning. The writer puts ImageJ's keys (unit=mm, spacing=, the
// resolution tags in pixels per mm without a unit, as ImageJ writes them), sharpct's exact
// spacing, origin, directions and the isovalue hint in every page's description.

#include "sharpct/detail/file_readers.hpp"
#include "sharpct/detail/text.hpp"
#include "sharpct/error.hpp"
#include "sharpct/io/formats.hpp"

#include <glob.h>
#include <tiffio.h>

#include <algorithm>
#include <array>
#include <cctype>
#include <cmath>
#include <cstdarg>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <iostream>
#include <memory>
#include <optional>
#include <set>
#include <sstream>
#include <string>
#include <system_error>
#include <vector>

namespace sharpct::io {

namespace fs = std::filesystem;

namespace {

// Uncompressed strips of about this size: small enough for any reader's strip buffer, large
// enough that the strip offset tables stay short.
constexpr std::size_t kStripBytes = std::size_t{64} << 10;
// Classic TIFF addresses 4 GiB; a file that might not fit is written as BigTIFF.
constexpr std::uint64_t kClassicTiffLimit = (std::uint64_t{1} << 32) - (std::uint64_t{1} << 24);

bool isDigit(char c) { return c >= '0' && c <= '9'; }

// Natural order: digit runs compare as numbers, so "slice_2" < "slice_10" and "slice_002" sits
// beside "slice_2"; other characters compare as bytes. Equal numbers written with different
// padding fall back to plain string order, so the order is total.
bool naturalLess(const std::string& a, const std::string& b) {
    std::size_t i = 0, j = 0;
    while (i < a.size() && j < b.size()) {
        if (isDigit(a[i]) && isDigit(b[j])) {
            std::size_t ie = i, je = j;
            while (ie < a.size() && isDigit(a[ie])) ++ie;
            while (je < b.size() && isDigit(b[je])) ++je;
            while (i + 1 < ie && a[i] == '0') ++i;  // leading zeros do not count
            while (j + 1 < je && b[j] == '0') ++j;
            if (ie - i != je - j) return ie - i < je - j;  // more digits: larger number
            const int c = a.compare(i, ie - i, b, j, je - j);
            if (c != 0) return c < 0;
            i = ie;
            j = je;
        } else {
            if (a[i] != b[j])
                return static_cast<unsigned char>(a[i]) < static_cast<unsigned char>(b[j]);
            ++i;
            ++j;
        }
    }
    if (i == a.size() && j == b.size()) return a < b;
    return i == a.size();
}

bool hasTiffExtension(const fs::path& p) {
    std::string ext = p.extension().string();
    std::transform(ext.begin(), ext.end(), ext.begin(),
                   [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
    return ext == ".tif" || ext == ".tiff";
}

std::string boxText(const Box& b) {
    const auto v = [](const Index3& p) {
        return "(" + std::to_string(p.x) + "," + std::to_string(p.y) + "," + std::to_string(p.z) +
               ")";
    };
    return "[" + v(b.lo) + ", " + v(b.hi) + ")";
}

/// One open TIFF file. libtiff's errors and warnings go to this object instead of stderr (the
/// per-file handlers of libtiff >= 4.5 leave the process-wide ones alone), so a failure can
/// quote libtiff's reason and unknown vendor tags do not litter the output.
class TiffFile {
public:
    TiffFile(const std::string& path, const char* mode) {
#if TIFFLIB_VERSION >= 20221213
        TIFFOpenOptions* opts = TIFFOpenOptionsAlloc();
        if (!opts) return;
        TIFFOpenOptionsSetErrorHandlerExtR(opts, &TiffFile::onError, this);
        TIFFOpenOptionsSetWarningHandlerExtR(opts, &TiffFile::onWarning, this);
        mTif = TIFFOpenExt(path.c_str(), mode, opts);
        TIFFOpenOptionsFree(opts);
#else
        mTif = TIFFOpen(path.c_str(), mode);
#endif
    }
    ~TiffFile() {
        if (mTif) TIFFClose(mTif);
    }
    TiffFile(const TiffFile&) = delete;  // libtiff holds `this` for its handlers
    TiffFile& operator=(const TiffFile&) = delete;

    TIFF* get() const { return mTif; }
    bool valid() const { return mTif != nullptr; }
    /// libtiff's first error since the last call, as " (libtiff: ...)", or empty; clears it.
    std::string takeError() {
        std::string e = mError.empty() ? std::string() : " (libtiff: " + mError + ")";
        mError.clear();
        return e;
    }

private:
    static int onError(TIFF*, void* self, const char* module, const char* fmt, va_list ap) {
        auto* file = static_cast<TiffFile*>(self);
        if (!file->mError.empty()) return 1;  // the first error is the cause, later ones echo it
        char text[512];
        std::vsnprintf(text, sizeof text, fmt, ap);
        file->mError = (module && *module ? std::string(module) + ": " : std::string()) + text;
        return 1;
    }
    static int onWarning(TIFF*, void*, const char*, const char*, va_list) { return 1; }

    TIFF* mTif = nullptr;
    std::string mError;
};

struct Slice {
    std::string file;
    tdir_t page = 0;
    bool multiPage = false;  // the stack is the pages of one file
};

std::string sliceName(const Slice& s) {
    return s.multiPage ? "page " + std::to_string(s.page) + " of TIFF file '" + s.file + "'"
                       : "TIFF slice '" + s.file + "'";
}

/// What a slice holds, and how it is cut into strips or tiles.
struct SliceLayout {
    std::uint32_t width = 0;
    std::uint32_t height = 0;
    ScalarType type = ScalarType::UInt8;
    bool tiled = false;
    std::uint32_t rowsPerStrip = 0;
    std::uint32_t tileWidth = 0;
    std::uint32_t tileHeight = 0;
    std::optional<std::array<double, 2>> pixelMm;  // from the resolution tags, if in cm/inch
    std::optional<std::array<double, 2>> pixelsPerUnit;  // the tags without a unit (ImageJ)
    std::string description;                             // ImageDescription
};

std::optional<ScalarType> typeFor(std::uint16_t bits, std::uint16_t format) {
    const bool isUnsigned = format == SAMPLEFORMAT_UINT || format == SAMPLEFORMAT_VOID;
    if (format == SAMPLEFORMAT_IEEEFP) {
        if (bits == 32) return ScalarType::Float32;
        if (bits == 64) return ScalarType::Float64;
        return std::nullopt;
    }
    if (!isUnsigned && format != SAMPLEFORMAT_INT) return std::nullopt;
    switch (bits) {
        case 8:
            return isUnsigned ? ScalarType::UInt8 : ScalarType::Int8;
        case 16:
            return isUnsigned ? ScalarType::UInt16 : ScalarType::Int16;
        case 32:
            return isUnsigned ? ScalarType::UInt32 : ScalarType::Int32;
        default:
            return std::nullopt;
    }
}

const char* sampleFormatName(std::uint16_t format) {
    switch (format) {
        case SAMPLEFORMAT_UINT:
            return "unsigned integer";
        case SAMPLEFORMAT_INT:
            return "signed integer";
        case SAMPLEFORMAT_IEEEFP:
            return "floating point";
        case SAMPLEFORMAT_VOID:
            return "untyped";
        case SAMPLEFORMAT_COMPLEXINT:
            return "complex integer";
        case SAMPLEFORMAT_COMPLEXIEEEFP:
            return "complex floating point";
        default:
            return "unknown";
    }
}

// Reads and checks the tags of the current directory of `file`.
SliceLayout describe(TiffFile& file, const std::string& name) {
    TIFF* tif = file.get();
    SliceLayout l;
    if (!TIFFGetField(tif, TIFFTAG_IMAGEWIDTH, &l.width) ||
        !TIFFGetField(tif, TIFFTAG_IMAGELENGTH, &l.height) || l.width == 0 || l.height == 0)
        throw FormatError(name + " has no image size" + file.takeError());
    std::uint16_t samples = 1, bits = 1, format = SAMPLEFORMAT_UINT, compression = 1;
    TIFFGetFieldDefaulted(tif, TIFFTAG_SAMPLESPERPIXEL, &samples);
    TIFFGetFieldDefaulted(tif, TIFFTAG_BITSPERSAMPLE, &bits);
    TIFFGetFieldDefaulted(tif, TIFFTAG_SAMPLEFORMAT, &format);
    TIFFGetFieldDefaulted(tif, TIFFTAG_COMPRESSION, &compression);
    if (samples != 1)
        throw FormatError(name + " has " + std::to_string(samples) +
                          " samples per pixel (RGB or with alpha?), expected 1 (grayscale)");
    std::uint16_t photometric = PHOTOMETRIC_MINISBLACK;
    TIFFGetField(tif, TIFFTAG_PHOTOMETRIC, &photometric);
    if (photometric == PHOTOMETRIC_PALETTE)
        throw FormatError(name + " is a palette (colour-mapped) image, expected grayscale");
    const std::optional<ScalarType> type = typeFor(bits, format);
    if (!type)
        throw FormatError(name + " has unsupported samples: " + std::to_string(bits) +
                          " bits per sample, " + sampleFormatName(format) +
                          " (expected 8, 16 or 32-bit integers or 32/64-bit floats)");
    l.type = *type;
    if (!TIFFIsCODECConfigured(compression))
        throw FormatError(name + " uses compression scheme " + std::to_string(compression) +
                          ", which this libtiff cannot decode");
    l.tiled = TIFFIsTiled(tif) != 0;
    if (l.tiled) {
        if (!TIFFGetField(tif, TIFFTAG_TILEWIDTH, &l.tileWidth) ||
            !TIFFGetField(tif, TIFFTAG_TILELENGTH, &l.tileHeight) || l.tileWidth == 0 ||
            l.tileHeight == 0)
            throw FormatError(name + " is tiled but has no valid tile size" + file.takeError());
        // Tiles are multiples of 16 and may overhang the image, never by a whole tile: a tile
        // size beyond that is corrupt, and decoding one would allocate its size.
        const auto fits = [](std::uint32_t tile, std::uint32_t image) {
            return tile <= (image + 15u) / 16u * 16u;
        };
        if (!fits(l.tileWidth, l.width) || !fits(l.tileHeight, l.height))
            throw FormatError(name + " has tiles of " + std::to_string(l.tileWidth) + " x " +
                              std::to_string(l.tileHeight) + " for an image of " +
                              std::to_string(l.width) + " x " + std::to_string(l.height) +
                              " (corrupt tile size)");
    } else {
        TIFFGetFieldDefaulted(tif, TIFFTAG_ROWSPERSTRIP, &l.rowsPerStrip);
        l.rowsPerStrip = std::clamp<std::uint32_t>(l.rowsPerStrip, 1, l.height);
    }
    std::uint16_t unit = RESUNIT_INCH;
    float xres = 0, yres = 0;
    TIFFGetFieldDefaulted(tif, TIFFTAG_RESOLUTIONUNIT, &unit);
    if (TIFFGetField(tif, TIFFTAG_XRESOLUTION, &xres) &&
        TIFFGetField(tif, TIFFTAG_YRESOLUTION, &yres) && std::isfinite(xres) &&
        std::isfinite(yres) && xres > 0 && yres > 0) {
        const std::array<double, 2> res{static_cast<double>(xres), static_cast<double>(yres)};
        // Only centimetres are taken without a description: "inch" is every writer's default.
        if (unit == RESUNIT_CENTIMETER)
            l.pixelMm = std::array<double, 2>{10.0 / res[0], 10.0 / res[1]};
        if (unit == RESUNIT_NONE) l.pixelsPerUnit = res;
    }
    char* text = nullptr;
    if (TIFFGetField(tif, TIFFTAG_IMAGEDESCRIPTION, &text) && text)
        l.description.assign(text, ::strnlen(text, std::size_t{1} << 16));
    (void)file.takeError();  // defaulted look-ups may have complained about nothing
    return l;
}

std::vector<Slice> listSlices(const std::string& spec) {
    const std::string who = "TIFF stack '" + spec + "'";
    std::error_code ec;
    std::vector<std::string> files;
    if (fs::is_directory(spec, ec)) {
        fs::directory_iterator it(spec, ec), end;
        if (ec) throw IoError(who + ": cannot list the folder: " + ec.message());
        for (; it != end; it.increment(ec)) {
            const fs::path& p = it->path();
            const std::string leaf = p.filename().string();
            if (!leaf.empty() && leaf[0] != '.' && hasTiffExtension(p) &&
                fs::is_regular_file(p, ec))
                files.push_back(p.string());
        }
        if (ec) throw IoError(who + ": cannot list the folder: " + ec.message());
        if (files.empty()) throw FormatError(who + ": the folder holds no .tif or .tiff files");
    } else if (fs::is_regular_file(spec, ec)) {
        return {Slice{spec, 0, true}};  // pages are counted when the file is opened
    } else if (spec.find_first_of("*?[") != std::string::npos) {
        glob_t g{};
        const int rc = ::glob(spec.c_str(), 0, nullptr, &g);
        if (rc == 0)
            for (std::size_t i = 0; i < g.gl_pathc; ++i)
                if (fs::is_regular_file(g.gl_pathv[i], ec)) files.emplace_back(g.gl_pathv[i]);
        ::globfree(&g);
        if (rc != 0 && rc != GLOB_NOMATCH) throw IoError(who + ": cannot expand the pattern");
        if (files.empty()) throw FormatError(who + ": no files match the pattern");
    } else {
        throw IoError(who + ": no such folder or file");
    }
    std::sort(files.begin(), files.end(), naturalLess);
    std::vector<Slice> slices;
    slices.reserve(files.size());
    for (std::string& f : files) slices.push_back(Slice{std::move(f), 0, false});
    return slices;
}

// ------------------------------------------------------------------------------------------
// ImageDescription: `key=value` lines. ImageJ's keys (ImageJ=, unit=, spacing= for z,
// xorigin=/yorigin=/zorigin= in pixels) for ImageJ and Fiji; sharpct's own, exact and in
// millimetres, for a round trip through our writer (sharpct.spacing=, sharpct.origin=,
// sharpct.directions= nine numbers, the unit vectors of grid x, y, z; isovalue=).

struct ImageDescription {
    double unitMm = 0.0;  // ImageJ's unit= in mm; 0: none or unknown
    std::optional<double> zSpacing;  // ImageJ's spacing=, in unit
    std::array<std::optional<double>, 3> originPixels;
    std::optional<Vec3d> spacingMm, originMm;
    std::optional<std::array<Vec3d, 3>> directions;
    std::optional<double> isovalue;
};

std::optional<std::vector<double>> parseNumberList(const std::string& text, std::size_t n) {
    std::vector<double> v;
    std::string item;
    std::istringstream in(text);
    while (std::getline(in, item, ',')) {
        double x = 0;
        if (!detail::parseDouble(detail::trim(item), x) || !std::isfinite(x)) return std::nullopt;
        v.push_back(x);
    }
    if (v.size() != n) return std::nullopt;
    return v;
}

ImageDescription parseDescription(const std::string& text, const std::string& slice) {
    ImageDescription d;
    std::istringstream in(text);
    std::string line;
    const bool imageJ = text.rfind("ImageJ=", 0) == 0;
    const auto bad = [&slice](const std::string& key, const std::string& value) {
        throw FormatError(slice + ": ImageDescription " + key + "=" + detail::excerpt(value) +
                          " is not what sharpct writes (expected finite numbers, comma "
                          "separated)");
    };
    while (std::getline(in, line)) {
        const std::size_t eq = line.find('=');
        if (eq == std::string::npos) continue;
        const std::string key = detail::trim(line.substr(0, eq));
        const std::string value = detail::trim(line.substr(eq + 1));
        if (key == "sharpct.spacing" || key == "sharpct.origin") {
            const auto v = parseNumberList(value, 3);
            if (!v) bad(key, value);
            (key == "sharpct.spacing" ? d.spacingMm : d.originMm) =
                Vec3d{(*v)[0], (*v)[1], (*v)[2]};
        } else if (key == "sharpct.directions") {
            const auto v = parseNumberList(value, 9);
            if (!v) bad(key, value);
            std::array<Vec3d, 3> m{};
            for (int i = 0; i < 9; ++i) m[i / 3][i % 3] = (*v)[i];
            d.directions = m;
        } else if (key == "isovalue") {
            const auto v = parseNumberList(value, 1);
            if (!v) bad(key, value);
            d.isovalue = (*v)[0];
        } else if (imageJ) {
            double x = 0;
            const bool number = detail::parseDouble(value, x) && std::isfinite(x);
            if (key == "unit") d.unitMm = detail::millimetresPerUnit(value);
            if (key == "spacing" && number && x > 0) d.zSpacing = x;
            for (int a = 0; a < 3; ++a)
                if (key == std::string(1, "xyz"[a]) + "origin" && number) d.originPixels[a] = x;
        }
    }
    return d;
}

// What our writer puts in the description (the same on every page or slice).
std::string formatDescription(const VolumeInfo& info) {
    const GridGeometry& g = info.geometry;
    const auto list = [](const double* v, int n) {
        std::string t;
        for (int i = 0; i < n; ++i) t += (i ? "," : "") + detail::formatDouble(v[i]);
        return t;
    };
    std::string t = "ImageJ=1.11a\nunit=mm\nspacing=" + detail::formatDouble(g.spacingMm[2]) +
                    "\nloop=false\n";
    for (int a = 0; a < 3; ++a)
        if (g.originMm[a] != 0.0)
            t += std::string(1, "xyz"[a]) + "origin=" +
                 detail::formatDouble(-g.originMm[a] / g.spacingMm[a]) + "\n";
    t += "sharpct.spacing=" + list(g.spacingMm.data(), 3) + "\n";
    t += "sharpct.origin=" + list(g.originMm.data(), 3) + "\n";
    if (!g.axisAligned()) t += "sharpct.directions=" + list(g.directions[0].data(), 9) + "\n";
    if (info.isovalueHint) t += "isovalue=" + detail::formatDouble(*info.isovalueHint) + "\n";
    return t;
}

// ------------------------------------------------------------------------------------------
// Reader

class TiffStackReader final : public VolumeReader {
public:
    explicit TiffStackReader(const std::string& spec);
    void readBox(const Box& box, void* out) override;

private:
    TiffFile& openSlice(Index z);
    void readGeometry(const std::string& slice);
    void readStrips(Index z, const Box& box, std::byte* out);
    void readTiles(Index z, const Box& box, std::byte* out);

    std::string mSpec;
    std::vector<Slice> mSlices;
    SliceLayout mFirst;  // every slice must match it
    // One open file at a time: the engine reads in z order, so a slice is rarely needed again
    // after the next one is opened, and a stack may hold more slices than the process may have
    // open files.
    std::unique_ptr<TiffFile> mOpen;
    std::string mOpenFile;
    Index mOpenZ = -1;
    SliceLayout mOpenLayout;
    std::vector<std::byte> mBuffer;  // one decoded strip or tile
};

TiffStackReader::TiffStackReader(const std::string& spec) : mSpec(spec) {
    mSlices = listSlices(spec);
    if (mSlices.size() == 1 && mSlices[0].multiPage) {
        TiffFile& f = openSlice(0);
        const tdir_t pages = TIFFNumberOfDirectories(f.get());
        for (tdir_t p = 1; p < pages; ++p) mSlices.push_back(Slice{spec, p, true});
    } else {
        openSlice(0);
    }
    mFirst = mOpenLayout;

    mInfo.sourcePath = spec;
    mInfo.format = "tiff";
    mInfo.type = mFirst.type;
    mInfo.geometry.dims = {static_cast<Index>(mFirst.width), static_cast<Index>(mFirst.height),
                           static_cast<Index>(mSlices.size())};
    readGeometry(sliceName(mSlices[0]));
}

// Spacing, origin, directions and the isovalue hint of the stack, from the first slice:
// the description's sharpct keys (exact, millimetres: what our writer puts there), else
// ImageJ's (`unit=`, `spacing=` for z, the resolution tags in pixels per unit for x and y,
// `xorigin=` ... in pixels), else the resolution tags in centimetres; what is still missing
// is 1 mm, with one warning.
void TiffStackReader::readGeometry(const std::string& slice) {
    const ImageDescription d = parseDescription(mFirst.description, slice);
    GridGeometry& g = mInfo.geometry;
    std::array<bool, 3> known{false, false, false};
    if (d.unitMm > 0.0) {
        if (mFirst.pixelsPerUnit) {
            g.spacingMm[0] = d.unitMm / (*mFirst.pixelsPerUnit)[0];
            g.spacingMm[1] = d.unitMm / (*mFirst.pixelsPerUnit)[1];
            known[0] = known[1] = true;
        }
        if (d.zSpacing) {
            g.spacingMm[2] = *d.zSpacing * d.unitMm;
            known[2] = true;
        }
    }
    if (!known[0] && mFirst.pixelMm) {
        g.spacingMm[0] = (*mFirst.pixelMm)[0];
        g.spacingMm[1] = (*mFirst.pixelMm)[1];
        known[0] = known[1] = true;
    }
    if (d.spacingMm) {
        g.spacingMm = *d.spacingMm;
        known = {true, true, true};
    }
    for (int a = 0; a < 3; ++a)
        if (d.originPixels[a]) g.originMm[a] = -*d.originPixels[a] * g.spacingMm[a];
    if (d.originMm) g.originMm = *d.originMm;
    if (d.directions) g.directions = *d.directions;
    mInfo.isovalueHint = d.isovalue;
    if (known[0] && known[2]) return;

    const Vec3d& s = g.spacingMm;
    std::ostringstream msg;
    msg << "TIFF stack '" << mSpec << "': ";
    if (known[0])
        msg << "no z spacing in the slices' metadata; using x,y spacing " << s[0] << ", " << s[1]
            << " mm and z spacing 1 mm";
    else if (known[2])
        msg << "no x,y spacing in the slices' metadata; using 1 mm and z spacing " << s[2]
            << " mm";
    else
        msg << "no spacing in the slices' metadata (resolution tags in centimetres or an "
               "ImageJ description); using 1 mm for all three";
    msg << "; give the real spacing with --spacing sx,sy,sz";
    sharpct::detail::warn(msg.str());
}

TiffFile& TiffStackReader::openSlice(Index z) {
    if (z == mOpenZ && mOpen) return *mOpen;
    const Slice& s = mSlices[static_cast<std::size_t>(z)];
    const std::string name = sliceName(s);
    mOpenZ = -1;
    if (!mOpen || mOpenFile != s.file) {
        mOpen.reset();
        std::error_code ec;
        if (!fs::is_regular_file(s.file, ec))
            throw IoError(name + ": the file does not exist (any more)");
        auto file = std::make_unique<TiffFile>(s.file, "r");
        if (!file->valid())
            throw FormatError(name + " is not a readable TIFF file" + file->takeError());
        mOpen = std::move(file);
        mOpenFile = s.file;
    }
    // Pages of one file: step to the next directory when reading forward, which costs one
    // directory read, where TIFFSetDirectory may walk the chain from the first page.
    const tdir_t current = TIFFCurrentDirectory(mOpen->get());
    if (current != s.page && !(current + 1 == s.page ? TIFFReadDirectory(mOpen->get())
                                                     : TIFFSetDirectory(mOpen->get(), s.page)))
        throw FormatError(name + " cannot be read" + mOpen->takeError());
    mOpenLayout = describe(*mOpen, name);
    if (z > 0) {
        const std::string first = sliceName(mSlices[0]);
        if (mOpenLayout.width != mFirst.width || mOpenLayout.height != mFirst.height)
            throw FormatError(name + " is " + std::to_string(mOpenLayout.width) + "x" +
                              std::to_string(mOpenLayout.height) + " pixels, expected " +
                              std::to_string(mFirst.width) + "x" + std::to_string(mFirst.height) +
                              " like " + first);
        if (mOpenLayout.type != mFirst.type)
            throw FormatError(name + " holds " + scalarTypeName(mOpenLayout.type) +
                              " samples, expected " + scalarTypeName(mFirst.type) + " like " +
                              first);
    }
    mOpenZ = z;
    return *mOpen;
}

void TiffStackReader::readBox(const Box& box, void* out) {
    if (box.empty()) return;
    if (!mInfo.geometry.vertexBox().contains(box))
        throw ValueError("TIFF stack '" + mSpec + "': box " + boxText(box) +
                         " is outside the grid " + boxText(mInfo.geometry.vertexBox()));
    if (!out) throw ValueError("TIFF stack '" + mSpec + "': null output buffer");
    const Index3 size = box.size();
    const std::size_t planeBytes =
        static_cast<std::size_t>(size.x * size.y) * scalarSize(mInfo.type);
    auto* bytes = static_cast<std::byte*>(out);
    for (Index z = box.lo.z; z < box.hi.z; ++z) {
        std::byte* plane = bytes + static_cast<std::size_t>(z - box.lo.z) * planeBytes;
        openSlice(z);
        if (mOpenLayout.tiled)
            readTiles(z, box, plane);
        else
            readStrips(z, box, plane);
        const Box planeBox{{box.lo.x, box.lo.y, z}, {box.hi.x, box.hi.y, z + 1}};
        checkSamples(planeBox, plane, mSlices[static_cast<std::size_t>(z)].file);
    }
}

// Strips are decoded whole (that is what compression allows) and only the rows and columns of
// the box are kept.
void TiffStackReader::readStrips(Index z, const Box& box, std::byte* out) {
    TIFF* tif = mOpen->get();
    const std::size_t ss = scalarSize(mInfo.type);
    const auto width = static_cast<Index>(mOpenLayout.width);
    const auto height = static_cast<Index>(mOpenLayout.height);
    const auto rps = static_cast<Index>(mOpenLayout.rowsPerStrip);
    const std::size_t rowOut = static_cast<std::size_t>(box.hi.x - box.lo.x) * ss;
    for (Index s0 = (box.lo.y / rps) * rps; s0 < box.hi.y; s0 += rps) {
        const Index rows = std::min(rps, height - s0);
        const std::uint32_t strip = TIFFComputeStrip(tif, static_cast<std::uint32_t>(s0), 0);
        const auto want = static_cast<tmsize_t>(rows * width) * static_cast<tmsize_t>(ss);
        mBuffer.resize(static_cast<std::size_t>(want));
        if (TIFFReadEncodedStrip(tif, strip, mBuffer.data(), want) != want)
            throw FormatError(sliceName(mSlices[static_cast<std::size_t>(z)]) +
                              ": cannot decode strip " + std::to_string(strip) + " (rows " +
                              std::to_string(s0) + " to " + std::to_string(s0 + rows - 1) +
                              "): truncated or corrupt data" + mOpen->takeError());
        mBytesRead += TIFFGetStrileByteCount(tif, strip);
        for (Index y = std::max(box.lo.y, s0); y < std::min(box.hi.y, s0 + rows); ++y)
            std::memcpy(out + static_cast<std::size_t>(y - box.lo.y) * rowOut,
                        mBuffer.data() + static_cast<std::size_t>((y - s0) * width + box.lo.x) * ss,
                        rowOut);
    }
}

void TiffStackReader::readTiles(Index z, const Box& box, std::byte* out) {
    TIFF* tif = mOpen->get();
    const std::size_t ss = scalarSize(mInfo.type);
    const auto tw = static_cast<Index>(mOpenLayout.tileWidth);
    const auto th = static_cast<Index>(mOpenLayout.tileHeight);
    const Index outWidth = box.hi.x - box.lo.x;
    const auto tileBytes = static_cast<tmsize_t>(tw * th) * static_cast<tmsize_t>(ss);
    mBuffer.resize(static_cast<std::size_t>(tileBytes));
    for (Index ty = (box.lo.y / th) * th; ty < box.hi.y; ty += th) {
        for (Index tx = (box.lo.x / tw) * tw; tx < box.hi.x; tx += tw) {
            const std::uint32_t tile = TIFFComputeTile(tif, static_cast<std::uint32_t>(tx),
                                                       static_cast<std::uint32_t>(ty), 0, 0);
            if (TIFFReadEncodedTile(tif, tile, mBuffer.data(), tileBytes) != tileBytes)
                throw FormatError(sliceName(mSlices[static_cast<std::size_t>(z)]) +
                                  ": cannot decode tile " + std::to_string(tile) + " at (" +
                                  std::to_string(tx) + ", " + std::to_string(ty) +
                                  "): truncated or corrupt data" + mOpen->takeError());
            mBytesRead += TIFFGetStrileByteCount(tif, tile);
            const Index xa = std::max(box.lo.x, tx), xb = std::min(box.hi.x, tx + tw);
            for (Index y = std::max(box.lo.y, ty); y < std::min(box.hi.y, ty + th); ++y)
                std::memcpy(
                    out + static_cast<std::size_t>((y - box.lo.y) * outWidth + xa - box.lo.x) * ss,
                    mBuffer.data() + static_cast<std::size_t>((y - ty) * tw + xa - tx) * ss,
                    static_cast<std::size_t>(xb - xa) * ss);
        }
    }
}

// ------------------------------------------------------------------------------------------
// Writer

/// An output file name with one printf-style integer conversion, e.g. "slice_%04d.tif". Parsed
/// here rather than handed to snprintf, so no user text is ever a format string.
struct NamePattern {
    std::string prefix, suffix;
    int width = 0;
    bool zeroPad = false;

    std::string format(Index z) const {
        std::string digits = std::to_string(z);
        if (static_cast<int>(digits.size()) < width)
            digits.insert(0, static_cast<std::size_t>(width) - digits.size(), zeroPad ? '0' : ' ');
        return prefix + digits + suffix;
    }
};

// `pattern` is a file name; `path` the whole output path, for messages.
NamePattern parsePattern(const std::string& pattern, const std::string& path) {
    const auto bad = [&](const std::string& why) {
        return ValueError("TIFF output pattern '" + path + "': " + why +
                          " (expected one integer conversion such as %04d, and %% for '%')");
    };
    NamePattern p;
    bool have = false;
    std::string* part = &p.prefix;
    for (std::size_t i = 0; i < pattern.size(); ++i) {
        if (pattern[i] != '%') {
            *part += pattern[i];
            continue;
        }
        if (i + 1 < pattern.size() && pattern[i + 1] == '%') {
            *part += '%';
            ++i;
            continue;
        }
        if (have) throw bad("more than one conversion");
        std::size_t j = i + 1;
        if (j < pattern.size() && pattern[j] == '0') {
            p.zeroPad = true;
            ++j;
        }
        while (j < pattern.size() && isDigit(pattern[j]) && p.width < 100)
            p.width = p.width * 10 + (pattern[j++] - '0');
        if (j >= pattern.size() || (pattern[j] != 'd' && pattern[j] != 'i' && pattern[j] != 'u'))
            throw bad("unsupported conversion at '" + pattern.substr(i) + "'");
        have = true;
        part = &p.suffix;
        i = j;
    }
    if (!have) throw bad("no conversion");
    return p;
}

class TiffStackWriter final : public VolumeWriter {
public:
    TiffStackWriter(const std::string& path, const VolumeInfo& info);
    void writeSlab(Index z0, Index z1, const void* data) override;
    void close() override;

private:
    enum class Mode { Folder, Pattern, MultiPage };
    void writePage(TiffFile& file, const std::string& name, Index z, const std::byte* plane);

    std::string mPath;
    VolumeInfo mInfo;
    Mode mMode = Mode::Folder;
    NamePattern mNames;                // Folder and Pattern modes
    std::unique_ptr<TiffFile> mMulti;  // MultiPage mode
    std::vector<std::byte> mStrip;
    std::string mDescription;  // formatDescription(mInfo)
    Index mNextZ = 0;
    bool mClosed = false;
};

TiffStackWriter::TiffStackWriter(const std::string& path, const VolumeInfo& info)
    : mPath(path), mInfo(info) {
    const std::string who = "TIFF output '" + path + "'";
    const Index3 d = info.geometry.dims;
    constexpr Index kMaxSide = 0xffffffff;
    if (d.x <= 0 || d.y <= 0 || d.z <= 0 || d.x > kMaxSide || d.y > kMaxSide)
        throw ValueError(who + ": volume dimensions " + std::to_string(d.x) + "x" +
                         std::to_string(d.y) + "x" + std::to_string(d.z) +
                         " must be positive (and x, y below 2^32)");
    for (double s : info.geometry.spacingMm)
        if (!std::isfinite(s) || s <= 0) throw ValueError(who + ": the spacing must be positive");
    mDescription = formatDescription(info);

    std::error_code ec;
    const fs::path outName = fs::path(path).filename();
    if (outName.string().find('%') != std::string::npos) {
        // Only the file name is a pattern; a '%' in a folder name is just a character.
        mMode = Mode::Pattern;
        mNames = parsePattern(outName.string(), path);
        mNames.prefix = (fs::path(path).parent_path() / mNames.prefix).string();
    } else if (hasTiffExtension(path) && !fs::is_directory(path, ec)) {
        mMode = Mode::MultiPage;
    } else {
        mMode = Mode::Folder;
        // Zero-padded to a common width, so tools that sort names as plain text keep z order.
        const int width = std::max<int>(4, static_cast<int>(std::to_string(d.z - 1).size()));
        mNames = NamePattern{(fs::path(path) / "slice_").string(), ".tif", width, true};
    }

    fs::path folder = path;
    if (mMode == Mode::Pattern) folder = fs::path(mNames.prefix).parent_path();
    if (mMode == Mode::MultiPage) folder = fs::path(path).parent_path();
    if (!folder.empty() && !fs::is_directory(folder, ec) && !fs::create_directories(folder, ec))
        throw IoError(who + ": cannot create the folder '" + folder.string() +
                      "': " + ec.message());

    if (mMode == Mode::Folder) {
        // A reader takes every TIFF file of a folder, so stale slices of an earlier, larger
        // volume would silently join this one. Our own names may be overwritten.
        std::set<std::string> ours;
        for (Index z = 0; z < d.z; ++z) ours.insert(fs::path(mNames.format(z)).filename().string());
        for (const auto& e : fs::directory_iterator(folder, ec)) {
            const std::string leaf = e.path().filename().string();
            if (hasTiffExtension(e.path()) && !leaf.empty() && leaf[0] != '.' && !ours.count(leaf))
                throw IoError(who + ": the folder already holds other TIFF files (e.g. '" + leaf +
                              "'), which would be read as part of this stack; choose an "
                              "empty folder");
        }
    }
    if (mMode == Mode::MultiPage) {
        const std::uint64_t bytes = static_cast<std::uint64_t>(d.volume()) * scalarSize(info.type) +
                                    static_cast<std::uint64_t>(d.z) * 4096;
        mMulti = std::make_unique<TiffFile>(path, bytes > kClassicTiffLimit ? "w8" : "w");
        if (!mMulti->valid()) throw IoError(who + ": cannot create the file" + mMulti->takeError());
    }
}

void TiffStackWriter::writePage(TiffFile& file, const std::string& name, Index z,
                                const std::byte* plane) {
    TIFF* tif = file.get();
    const Index3 d = mInfo.geometry.dims;
    const std::size_t ss = scalarSize(mInfo.type);
    const std::size_t rowBytes = static_cast<std::size_t>(d.x) * ss;
    const auto rps = static_cast<std::uint32_t>(
        std::clamp<std::size_t>(kStripBytes / rowBytes, 1, static_cast<std::size_t>(d.y)));
    const bool isFloat = mInfo.type == ScalarType::Float32 || mInfo.type == ScalarType::Float64;
    const bool isSigned = mInfo.type == ScalarType::Int8 || mInfo.type == ScalarType::Int16 ||
                          mInfo.type == ScalarType::Int32;
    const int format = isFloat    ? SAMPLEFORMAT_IEEEFP
                       : isSigned ? SAMPLEFORMAT_INT
                                  : SAMPLEFORMAT_UINT;
    const Vec3d& s = mInfo.geometry.spacingMm;
    // Only content-derived tags: no DateTime or Software, so equal volumes give equal files.
    // The resolution (pixels per cm) carries the x,y spacing; libtiff stores it as a rational
    // of float precision.
    bool ok = TIFFSetField(tif, TIFFTAG_IMAGEWIDTH, static_cast<std::uint32_t>(d.x)) &&
              TIFFSetField(tif, TIFFTAG_IMAGELENGTH, static_cast<std::uint32_t>(d.y)) &&
              TIFFSetField(tif, TIFFTAG_BITSPERSAMPLE, static_cast<int>(8 * ss)) &&
              TIFFSetField(tif, TIFFTAG_SAMPLESPERPIXEL, 1) &&
              TIFFSetField(tif, TIFFTAG_SAMPLEFORMAT, format) &&
              TIFFSetField(tif, TIFFTAG_PHOTOMETRIC, PHOTOMETRIC_MINISBLACK) &&
              TIFFSetField(tif, TIFFTAG_PLANARCONFIG, PLANARCONFIG_CONTIG) &&
              TIFFSetField(tif, TIFFTAG_COMPRESSION, COMPRESSION_NONE) &&
              TIFFSetField(tif, TIFFTAG_ROWSPERSTRIP, rps) &&
              TIFFSetField(tif, TIFFTAG_RESOLUTIONUNIT, RESUNIT_NONE) &&
              TIFFSetField(tif, TIFFTAG_XRESOLUTION, 1.0 / s[0]) &&
              TIFFSetField(tif, TIFFTAG_YRESOLUTION, 1.0 / s[1]) &&
              TIFFSetField(tif, TIFFTAG_IMAGEDESCRIPTION, mDescription.c_str());
    if (ok && mMode == Mode::MultiPage) {
        ok = TIFFSetField(tif, TIFFTAG_SUBFILETYPE, FILETYPE_PAGE);
        if (ok && d.z <= 0xffff)
            ok = TIFFSetField(tif, TIFFTAG_PAGENUMBER, static_cast<int>(z), static_cast<int>(d.z));
    }
    if (!ok) throw IoError(name + ": cannot set the TIFF tags" + file.takeError());
    for (Index y0 = 0, strip = 0; y0 < d.y; y0 += rps, ++strip) {
        const std::size_t bytes =
            static_cast<std::size_t>(std::min<Index>(rps, d.y - y0)) * rowBytes;
        // libtiff may modify what it writes in place; the caller's data is const.
        mStrip.assign(plane + static_cast<std::size_t>(y0) * rowBytes,
                      plane + static_cast<std::size_t>(y0) * rowBytes + bytes);
        if (TIFFWriteEncodedStrip(tif, static_cast<std::uint32_t>(strip), mStrip.data(),
                                  static_cast<tmsize_t>(bytes)) < 0)
            throw IoError(name + ": cannot write strip " + std::to_string(strip) +
                          file.takeError());
    }
    if (!TIFFWriteDirectory(tif))
        throw IoError(name + ": cannot write the TIFF directory" + file.takeError());
}

void TiffStackWriter::writeSlab(Index z0, Index z1, const void* data) {
    const std::string who = "TIFF output '" + mPath + "'";
    if (mClosed) throw ValueError(who + ": writeSlab after close()");
    const Index3 d = mInfo.geometry.dims;
    const std::string slab =
        "slab of planes [" + std::to_string(z0) + ", " + std::to_string(z1) + ")";
    if (z0 != mNextZ)
        throw ValueError(who + ": " + slab + " is out of order; the next plane is " +
                         std::to_string(mNextZ));
    if (z1 <= z0 || z1 > d.z)
        throw ValueError(who + ": " + slab +
                         " is empty or ends past the last plane (the volume has " +
                         std::to_string(d.z) + ")");
    if (!data) throw ValueError(who + ": null data for planes from " + std::to_string(z0));
    const std::size_t planeBytes = static_cast<std::size_t>(d.x * d.y) * scalarSize(mInfo.type);
    const auto* bytes = static_cast<const std::byte*>(data);
    for (Index z = z0; z < z1; ++z) {
        const std::byte* plane = bytes + static_cast<std::size_t>(z - z0) * planeBytes;
        if (mMode == Mode::MultiPage) {
            writePage(*mMulti, "page " + std::to_string(z) + " of TIFF file '" + mPath + "'", z,
                      plane);
        } else {
            const std::string file = mNames.format(z);
            const std::string name = "TIFF slice '" + file + "'";
            TiffFile f(file, planeBytes + 4096 > kClassicTiffLimit ? "w8" : "w");
            if (!f.valid()) throw IoError(name + ": cannot create the file" + f.takeError());
            writePage(f, name, z, plane);
        }
        mNextZ = z + 1;
    }
}

void TiffStackWriter::close() {
    if (mClosed) return;
    mClosed = true;
    mMulti.reset();  // every page and directory is already written; this frees libtiff state
    if (mNextZ != mInfo.geometry.dims.z)
        throw ValueError("TIFF output '" + mPath + "': closed after " + std::to_string(mNextZ) +
                         " of " + std::to_string(mInfo.geometry.dims.z) +
                         " planes; the stack is incomplete");
}

}  // namespace

std::unique_ptr<VolumeReader> openTiffStack(const std::string& folderOrGlob) {
    return std::make_unique<TiffStackReader>(folderOrGlob);
}

std::unique_ptr<VolumeWriter> createTiffWriter(const std::string& path, const VolumeInfo& info) {
    return std::make_unique<TiffStackWriter>(path, info);
}

}  // namespace sharpct::io
