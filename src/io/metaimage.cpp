// The MetaImage reader (ITK's .mha / .mhd): a text header of `Key = Value` lines ending with
// ElementDataFile, then raw samples (pread layout) or one zlib stream (forward-only layout),
// both from detail/file_readers.hpp; and the MetaImage writer (.mha LOCAL raw, or .mhd with a
// <stem>.raw beside it), on the shared slab layout of detail/file_writers.hpp.
//
// Keys are matched case-insensitively. Understood: ObjectType (Image), NDims (3), DimSize,
// ElementType (MET_UCHAR, MET_CHAR, MET_USHORT, MET_SHORT, MET_UINT, MET_INT, MET_ULONG,
// MET_LONG, MET_FLOAT, MET_DOUBLE; MetaIO's LONG types are 32-bit), ElementSpacing (else
// ElementSize), Offset / Origin / Position, TransformMatrix / Rotation / Orientation and
// AnatomicalOrientation (see readDirections; world coordinates are the file's, LPS for ITK),
// BinaryData (True), BinaryDataByteOrderMSB / ByteOrderMSB / ElementByteOrderMSB,
// CompressedData (zlib), CompressedDataSize, HeaderSize (bytes to skip in a separate data file;
// -1: the data are the last bytes of the file, uncompressed only), ElementNumberOfChannels (1),
// ElementDataFile (LOCAL or one file name; LIST and file patterns are rejected) and a custom
// `Isovalue` (the isovalue hint). Every other key is kept in VolumeInfo::keyValues.
#include "sharpct/detail/file_readers.hpp"
#include "sharpct/detail/file_writers.hpp"
#include "sharpct/detail/text.hpp"
#include "sharpct/error.hpp"
#include "sharpct/io/formats.hpp"

#include <algorithm>
#include <array>
#include <cctype>
#include <cmath>
#include <fstream>
#include <initializer_list>
#include <iterator>
#include <limits>
#include <map>
#include <optional>
#include <vector>

namespace fs = std::filesystem;

namespace sharpct::io {

namespace {

using detail::excerpt;
using detail::parseDouble;
using detail::parseInt64;
using detail::splitWhitespace;
using detail::toLower;
using detail::trim;

struct MetaEntry {
    int lineNo = 0;
    std::string key;    // as written
    std::string value;  // trimmed
};

class MetaHeader {
public:
    explicit MetaHeader(const std::string& path) : mPath(path) { read(); }

    const MetaEntry* find(const char* lowerKey) const {
        const auto it = mEntries.find(lowerKey);
        return it == mEntries.end() ? nullptr : &it->second;
    }
    /// The first of several synonyms that is present; a FormatError if two disagree.
    const MetaEntry* findAny(std::initializer_list<const char*> keys,
                             bool (*same)(const std::string&, const std::string&)) const {
        const MetaEntry* found = nullptr;
        for (const char* k : keys) {
            const MetaEntry* e = find(k);
            if (!e) continue;
            if (found && !same(found->value, e->value)) contradiction(*found, *e);
            if (!found) found = e;
        }
        return found;
    }
    const MetaEntry& require(const char* lowerKey, const char* shown) const {
        const MetaEntry* e = find(lowerKey);
        if (!e) throw FormatError(mPath + ": missing required key '" + shown + "'");
        return *e;
    }
    [[noreturn]] void entryError(const MetaEntry& e, const std::string& what) const {
        throw FormatError(mPath + ": " + e.key + " (header line " + std::to_string(e.lineNo) +
                          "): " + what);
    }
    [[noreturn]] void contradiction(const MetaEntry& a, const MetaEntry& b) const {
        throw FormatError(mPath + ": contradictory header: " + a.key + " = " + excerpt(a.value) +
                          " (line " + std::to_string(a.lineNo) + ") but " + b.key + " = " +
                          excerpt(b.value) + " (line " + std::to_string(b.lineNo) + ")");
    }

    const std::map<std::string, MetaEntry>& entries() const { return mEntries; }
    /// Bytes of the header, up to and including the ElementDataFile line.
    std::uint64_t headerBytes() const { return mHeaderBytes; }

private:
    void read() {
        detail::requireFile(mPath);
        std::ifstream in(mPath, std::ios::binary);
        if (!in) throw IoError(mPath + ": cannot open");
        std::streambuf& sb = *in.rdbuf();
        constexpr std::size_t kMaxLine = std::size_t{1} << 16;
        constexpr int kMaxLines = 10000;
        std::string line;
        for (int lineNo = 1; lineNo <= kMaxLines; ++lineNo) {
            line.clear();
            bool any = false;
            for (;;) {
                const int c = sb.sbumpc();
                if (c == std::char_traits<char>::eof()) break;
                any = true;
                ++mHeaderBytes;
                if (c == '\n') break;
                if (c == '\0' || line.size() >= kMaxLine)
                    throw FormatError(mPath + ": not a MetaImage header (binary data at line " +
                                      std::to_string(lineNo) + " before ElementDataFile)");
                line += static_cast<char>(c);
            }
            if (in.bad()) throw IoError(mPath + ": read error in the header");
            if (!any) break;
            const std::string t = trim(line);
            if (t.empty() || t[0] == '#') continue;
            const std::size_t eq = t.find('=');
            if (eq == std::string::npos || eq == 0)
                throw FormatError(mPath + ": header line " + std::to_string(lineNo) +
                                  ": expected 'Key = Value', found " + excerpt(t));
            MetaEntry e{lineNo, trim(t.substr(0, eq)), trim(t.substr(eq + 1))};
            const std::string key = toLower(e.key);
            const auto it = mEntries.find(key);
            if (it != mEntries.end()) {
                if (it->second.value != e.value) contradiction(it->second, e);
            } else {
                mEntries.emplace(key, e);
            }
            // ElementDataFile ends the header: what follows is the data (LOCAL).
            if (key == "elementdatafile") return;
        }
        throw FormatError(mPath + ": missing ElementDataFile (the key that ends a MetaImage "
                                  "header) - not a MetaImage file?");
    }

    std::string mPath;
    std::map<std::string, MetaEntry> mEntries;  // by lowercase key
    std::uint64_t mHeaderBytes = 0;
};

bool sameText(const std::string& a, const std::string& b) {
    return detail::normalizeWords(a) == detail::normalizeWords(b);
}

bool sameNumbers(const std::string& a, const std::string& b) {
    const auto ta = splitWhitespace(a), tb = splitWhitespace(b);
    if (ta.size() != tb.size()) return false;
    for (std::size_t i = 0; i < ta.size(); ++i) {
        double x = 0, y = 0;
        if (!parseDouble(ta[i], x) || !parseDouble(tb[i], y) || x != y) return false;
    }
    return true;
}

bool parseBool(const MetaHeader& h, const MetaEntry& e) {
    const std::string v = toLower(e.value);
    if (v == "true" || v == "1" || v == "yes") return true;
    if (v == "false" || v == "0" || v == "no") return false;
    h.entryError(e, "expected True or False, found " + excerpt(e.value));
}

std::vector<double> parseNumbers(const MetaHeader& h, const MetaEntry& e, std::size_t n) {
    const std::vector<std::string> t = splitWhitespace(e.value);
    if (t.size() != n)
        h.entryError(e, "expected " + std::to_string(n) + " numbers, found " + excerpt(e.value));
    std::vector<double> out(n);
    for (std::size_t i = 0; i < n; ++i)
        if (!parseDouble(t[i], out[i]) || !std::isfinite(out[i]))
            h.entryError(e, "expected a finite number, found " + excerpt(t[i]));
    return out;
}

ScalarType parseElementType(const MetaHeader& h, const MetaEntry& e) {
    struct Name {
        const char* name;
        ScalarType type;
    };
    static const Name kNames[] = {
        {"met_uchar", ScalarType::UInt8},   {"met_char", ScalarType::Int8},
        {"met_ushort", ScalarType::UInt16}, {"met_short", ScalarType::Int16},
        {"met_uint", ScalarType::UInt32},   {"met_int", ScalarType::Int32},
        {"met_ulong", ScalarType::UInt32},  {"met_long", ScalarType::Int32},
        {"met_float", ScalarType::Float32}, {"met_double", ScalarType::Float64},
    };
    const std::string v = toLower(e.value);
    for (const Name& n : kNames)
        if (v == n.name) return n.type;
    h.entryError(e, "unsupported element type " + excerpt(e.value) +
                        " (sharpct reads MET_UCHAR, MET_CHAR, MET_USHORT, MET_SHORT, MET_UINT, "
                        "MET_INT, MET_FLOAT and MET_DOUBLE)");
}

// Keys with a meaning in MetaIO (or here); the others are the image's own metadata.
bool isStandardKey(const std::string& lowerKey) {
    static const char* const kKnown[] = {
        "objecttype", "objectsubtype", "ndims", "dimsize", "elementtype", "elementspacing",
        "elementsize", "offset", "origin", "position", "transformmatrix", "rotation",
        "orientation", "centerofrotation", "anatomicalorientation", "binarydata",
        "binarydatabyteordermsb", "byteordermsb", "elementbyteordermsb", "compresseddata",
        "compresseddatasize", "headersize", "elementnumberofchannels", "elementdatafile",
        "elementmin", "elementmax", "isovalue", "comment", "name", "id", "parentid", "color"};
    return std::find(std::begin(kKnown), std::end(kKnown), lowerKey) != std::end(kKnown);
}

const char* metaTypeName(ScalarType t) {
    switch (t) {
        case ScalarType::UInt8: return "MET_UCHAR";
        case ScalarType::Int8: return "MET_CHAR";
        case ScalarType::UInt16: return "MET_USHORT";
        case ScalarType::Int16: return "MET_SHORT";
        case ScalarType::UInt32: return "MET_UINT";
        case ScalarType::Int32: return "MET_INT";
        case ScalarType::Float32: return "MET_FLOAT";
        case ScalarType::Float64: return "MET_DOUBLE";
    }
    return "MET_NONE";
}

// AnatomicalOrientation in ITK's convention: letter d names the side grid axis d comes from,
// in ITK's LPS world (+x left, +y posterior, +z superior): the identity is "RAI".
constexpr const char* kFromSide[3][2] = {{"R", "L"}, {"A", "P"}, {"I", "S"}};

// The code of directions, each axis named by its largest world component.
std::string orientationCode(const GridGeometry& g) {
    std::string code;
    for (const Vec3d& u : g.directions) {
        int k = 0;
        for (int c = 1; c < 3; ++c)
            if (std::abs(u[c]) > std::abs(u[k])) k = c;
        code += kFromSide[k][u[k] < 0.0 ? 1 : 0];
    }
    return code;
}

// Directions from a code such as "RAI" or "LPS"; nullopt unless it names each axis once.
std::optional<std::array<Vec3d, 3>> directionsOfCode(const std::string& value) {
    const std::string code = detail::toLower(value);
    if (code.size() != 3) return std::nullopt;
    std::array<Vec3d, 3> dirs{};
    bool used[3] = {false, false, false};
    for (int d = 0; d < 3; ++d) {
        bool found = false;
        for (int k = 0; k < 3 && !found; ++k)
            for (int sign = 0; sign < 2 && !found; ++sign)
                if (code[d] == std::tolower(static_cast<unsigned char>(kFromSide[k][sign][0])) &&
                    !used[k]) {
                    used[k] = found = true;
                    dirs[d][k] = sign ? -1.0 : 1.0;
                }
        if (!found) return std::nullopt;
    }
    return dirs;
}

// TransformMatrix (alias Rotation, Orientation): nine numbers, the unit world vectors of grid
// axes x, y, z one after the other (ITK's direction matrix column by column). Without it,
// AnatomicalOrientation gives the directions; with both, TransformMatrix wins and a code
// that disagrees is reported.
void readDirections(const MetaHeader& h, const std::string& path, GridGeometry& g) {
    const MetaEntry* fCode = h.find("anatomicalorientation");
    std::optional<std::array<Vec3d, 3>> fromCode;
    if (fCode && fCode->value.find('?') == std::string::npos) {
        fromCode = directionsOfCode(fCode->value);
        if (!fromCode)
            h.entryError(*fCode, "expected three of R/L, A/P, I/S, one for each axis (e.g. "
                                 "RAI), found " + excerpt(fCode->value));
    }
    const MetaEntry* e = h.findAny({"transformmatrix", "rotation", "orientation"}, sameNumbers);
    if (!e) {
        if (fromCode) g.directions = *fromCode;
        return;
    }
    const std::vector<double> m = parseNumbers(h, *e, 9);
    for (int d = 0; d < 3; ++d) {
        const Vec3d v{m[3 * d], m[3 * d + 1], m[3 * d + 2]};
        const double len = std::sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
        if (!(len > 0.0))
            h.entryError(*e, "the direction of axis " + std::to_string(d) + " is zero");
        // Unit vectors within rounding are kept as written, so a round trip keeps the bits
        // (and the identity stays the identity).
        const bool unit = std::abs(len - 1.0) <= 4 * std::numeric_limits<double>::epsilon();
        for (int c = 0; c < 3; ++c) g.directions[d][c] = unit ? v[c] : v[c] / len;
    }
    checkDirections(g, path, e->key + " (header line " + std::to_string(e->lineNo) + ")");
    if (fromCode && detail::toLower(orientationCode(g)) != detail::toLower(fCode->value))
        detail::warn(path + ": AnatomicalOrientation " + fCode->value + " disagrees with " +
                     e->key + " (" + orientationCode(g) + " in ITK's convention); using " + e->key);
}

/// The image's header fields: 3-D, scalar, binary; its grid (sizes, spacing, origin,
/// directions) and sample type.
VolumeInfo readImageInfo(const MetaHeader& h, const std::string& path) {
    if (const MetaEntry* e = h.find("objecttype"))
        if (toLower(e->value) != "image")
            h.entryError(*e, "expected ObjectType Image, found " + excerpt(e->value));
    const MetaEntry& fNDims = h.require("ndims", "NDims");
    std::int64_t ndims = 0;
    if (!parseInt64(fNDims.value, ndims) || ndims != 3)
        h.entryError(fNDims, "sharpct reads 3-D images: NDims must be 3, found " +
                                 excerpt(fNDims.value));
    const MetaEntry& fDims = h.require("dimsize", "DimSize");
    Index3 dims;
    {
        const std::vector<std::string> t = splitWhitespace(fDims.value);
        if (t.size() != 3) h.entryError(fDims, "expected 3 sizes, found " + excerpt(fDims.value));
        for (int d = 0; d < 3; ++d) {
            std::int64_t v = 0;
            if (!parseInt64(t[d], v) || v <= 0)
                h.entryError(fDims, "sizes must be positive integers, found " + excerpt(t[d]));
            dims[d] = v;
        }
    }
    const ScalarType type = parseElementType(h, h.require("elementtype", "ElementType"));
    if (const MetaEntry* e = h.find("elementnumberofchannels")) {
        std::int64_t c = 0;
        if (!parseInt64(e->value, c) || c != 1)
            h.entryError(*e, "sharpct reads scalar images: expected 1 channel, found " +
                                 excerpt(e->value));
    }
    if (const MetaEntry* e = h.find("binarydata"))
        if (!parseBool(h, *e))
            h.entryError(*e, "ASCII data (BinaryData = False) are not supported");

    GridGeometry g;
    g.dims = dims;
    const MetaEntry* fSpacing = h.find("elementspacing");
    if (!fSpacing) fSpacing = h.find("elementsize");
    if (fSpacing) {
        const std::vector<double> s = parseNumbers(h, *fSpacing, 3);
        for (int d = 0; d < 3; ++d) {
            if (!(s[d] > 0.0)) h.entryError(*fSpacing, "spacings must be positive");
            g.spacingMm[d] = s[d];
        }
    } else {
        detail::warn(path + ": no ElementSpacing given, using spacing 1");
    }
    if (const MetaEntry* e = h.findAny({"offset", "origin", "position"}, sameNumbers)) {
        const std::vector<double> o = parseNumbers(h, *e, 3);
        g.originMm = {o[0], o[1], o[2]};
    }
    readDirections(h, path, g);
    VolumeInfo info;
    info.geometry = g;
    info.type = type;
    info.sourcePath = path;
    info.format = "mha";
    return info;
}

/// Where and how the samples are stored.
struct DataLayout {
    fs::path file;                               ///< the header's own file for LOCAL data
    std::uint64_t base = 0;                      ///< byte offset of the samples (or of the stream)
    bool bigEndian = false, compressed = false;
    std::optional<std::uint64_t> compressedSize;
    std::int64_t headerSize = 0;                 ///< -1: the data end the file
};

DataLayout locateData(const MetaHeader& h, const std::string& path) {
    DataLayout d;
    if (const MetaEntry* e = h.findAny(
            {"binarydatabyteordermsb", "byteordermsb", "elementbyteordermsb"}, sameText))
        d.bigEndian = parseBool(h, *e);
    if (const MetaEntry* e = h.find("compresseddata")) d.compressed = parseBool(h, *e);
    if (const MetaEntry* e = h.find("compresseddatasize")) {
        std::int64_t v = 0;
        if (!parseInt64(e->value, v) || v <= 0)
            h.entryError(*e, "expected a positive byte count, found " + excerpt(e->value));
        d.compressedSize = static_cast<std::uint64_t>(v);
    }
    const MetaEntry* fHeaderSize = h.find("headersize");
    if (fHeaderSize && (!parseInt64(fHeaderSize->value, d.headerSize) || d.headerSize < -1))
        h.entryError(*fHeaderSize, "expected a byte count or -1, found " +
                                       excerpt(fHeaderSize->value));
    if (d.headerSize == -1 && d.compressed && !d.compressedSize)
        h.entryError(*fHeaderSize, "HeaderSize = -1 (data at the end of the file) needs "
                                   "CompressedDataSize for compressed data");

    // Where the data are.
    const MetaEntry& fData = h.require("elementdatafile", "ElementDataFile");
    const std::vector<std::string> tokens = splitWhitespace(fData.value);
    if (tokens.empty()) h.entryError(fData, "expected LOCAL or a file name, found nothing");
    const std::string first = toLower(tokens[0]);
    if (first == "list")
        h.entryError(fData, "ElementDataFile = LIST (one file per slice) is not supported "
                            "(expected LOCAL or a single data file)");
    if (tokens.size() >= 4 && tokens[0].find('%') != std::string::npos)
        h.entryError(fData, "a file pattern " + excerpt(fData.value) +
                                " (one file per slice) is not supported (expected LOCAL or a "
                                "single data file)");
    const bool local = first == "local";
    d.file = path;
    d.base = h.headerBytes();
    if (!local) {
        d.file = fs::path(fData.value);
        if (d.file.is_relative()) d.file = fs::path(path).parent_path() / d.file;
        d.file = d.file.lexically_normal();
        detail::requireFile(d.file, "data file named by " + path + " ElementDataFile");
        d.base = 0;
    }
    // HeaderSize skips bytes at the start of a separate data file; for LOCAL data the header
    // itself is what precedes them.
    if (!local && d.headerSize > 0) d.base = static_cast<std::uint64_t>(d.headerSize);
    return d;
}

/// The isovalue hint and the non-standard keys of the header.
void readKeyValues(const MetaHeader& h, VolumeInfo& info) {
    for (const auto& [key, e] : h.entries()) {
        if (key == "isovalue") {
            double iso = 0;
            if (!parseDouble(e.value, iso) || !std::isfinite(iso))
                h.entryError(e, "expected a finite number, found " + excerpt(e.value));
            info.isovalueHint = iso;
        }
        if (!isStandardKey(key)) info.keyValues[e.key] = e.value;
    }
}

/// The reader of the samples, their size checked against the file.
std::unique_ptr<VolumeReader> openData(VolumeInfo info, const DataLayout& d) {
    const std::string path = info.sourcePath;
    const std::uint64_t dataBytes = detail::volumeBytes(path, info.geometry.dims, info.type);
    const std::uint64_t fileSize = detail::fileSizeOf(d.file);
    if (d.compressed) {
        std::uint64_t start = d.base;
        if (d.compressedSize) {
            if (d.headerSize == -1) {
                if (fileSize < *d.compressedSize)
                    throw FormatError(d.file.string() + ": truncated: CompressedDataSize says " +
                                      std::to_string(*d.compressedSize) + " bytes, file has " +
                                      std::to_string(fileSize));
                start = fileSize - *d.compressedSize;
            } else if (fileSize < start + *d.compressedSize) {
                throw FormatError(d.file.string() + ": truncated: CompressedDataSize says " +
                                  std::to_string(*d.compressedSize) + " bytes, file has " +
                                  std::to_string(fileSize > start ? fileSize - start : 0) +
                                  " after byte " + std::to_string(start));
            }
        }
        return detail::makeInflatingReader(std::move(info), d.file, start, 0,
                                           detail::ZFormat::Zlib, d.bigEndian);
    }
    if (d.headerSize == -1) {
        if (fileSize < d.base + dataBytes)
            throw FormatError(d.file.string() + ": truncated: needs " +
                              std::to_string(d.base + dataBytes) + " bytes, file has " +
                              std::to_string(fileSize));
        return detail::makeRawFileReader(std::move(info), d.file, fileSize - dataBytes,
                                         d.bigEndian);
    }
    detail::checkExactDataSize(d.file, d.base, dataBytes, "header " + path + " describes");
    return detail::makeRawFileReader(std::move(info), d.file, d.base, d.bigEndian);
}

}  // namespace

std::unique_ptr<VolumeReader> openMetaImage(const std::string& path) {
    const MetaHeader h(path);
    VolumeInfo info = readImageInfo(h, path);
    const DataLayout data = locateData(h, path);
    readKeyValues(h, info);
    return openData(std::move(info), data);
}

std::unique_ptr<VolumeWriter> createMetaImageWriter(const std::string& path,
                                                    const VolumeInfo& info) {
    detail::checkWritableInfo(path, info);
    const fs::path target(path);
    const std::string ext = toLower(target.extension().string());
    if (ext != ".mha" && ext != ".mhd")
        throw ValueError(path + ": a MetaImage output must end in .mha (one file) or .mhd (with "
                                "a .raw beside it)");
    const bool local = ext == ".mha";
    const fs::path dataFile = local ? target : fs::path(target).replace_extension(".raw");

    const GridGeometry& g = info.geometry;
    auto triple = [](const auto& v) {
        return detail::formatDouble(static_cast<double>(v[0])) + " " +
               detail::formatDouble(static_cast<double>(v[1])) + " " +
               detail::formatDouble(static_cast<double>(v[2]));
    };
    std::string hdr = "ObjectType = Image\nNDims = 3\nBinaryData = True\n"
                      "BinaryDataByteOrderMSB = False\nCompressedData = False\n";
    hdr += "TransformMatrix = " + triple(g.directions[0]) + " " + triple(g.directions[1]) + " " +
           triple(g.directions[2]) + "\n";
    hdr += "Offset = " + triple(g.originMm) + "\n";
    hdr += "CenterOfRotation = 0 0 0\nAnatomicalOrientation = " + orientationCode(g) + "\n";
    hdr += "ElementSpacing = " + triple(g.spacingMm) + "\n";
    hdr += "DimSize = " + std::to_string(g.dims.x) + " " + std::to_string(g.dims.y) + " " +
           std::to_string(g.dims.z) + "\n";
    hdr += "ElementNumberOfChannels = 1\n";
    if (info.isovalueHint) hdr += "Isovalue = " + detail::formatDouble(*info.isovalueHint) + "\n";
    for (const auto& [key, value] : info.keyValues) {
        // MetaIO has no escaping: a key must be one word without '=', a value one line.
        const bool keyOk = !key.empty() && key.find_first_of("= \t\r\n#") == std::string::npos &&
                           !isStandardKey(toLower(key));
        const bool valueOk = value.find_first_of("\r\n") == std::string::npos &&
                             trim(value) == value;
        if (keyOk && valueOk) hdr += key + " = " + value + "\n";
        else if (toLower(key) != "isovalue")
            detail::warn(path + ": key '" + key + "' cannot be written to a MetaImage header; "
                                "dropped");
    }
    hdr += std::string("ElementType = ") + metaTypeName(info.type) + "\n";
    hdr += "ElementDataFile = " + (local ? std::string("LOCAL") : dataFile.filename().string()) +
           "\n";

    detail::StreamWriterSpec spec;
    spec.dataFile = dataFile;
    if (local) {
        spec.prefix = hdr;
    } else {
        spec.headerFile = target;
        spec.headerText = hdr;
    }
    return detail::makeStreamWriter(info, std::move(spec));
}

}  // namespace sharpct::io
