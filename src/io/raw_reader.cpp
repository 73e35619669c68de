// Headerless raw volumes (described by RawOptions) and Volume Graphics .vgi headers, which
// describe a raw .vol file. Both read through the pread layout of detail/file_readers.hpp.
//
// The .vgi layout sharpct understands (as written by VGStudio and read by DREAM3D, open_iA):
// INI-like text, `{volume1}` blocks holding `[sections]` of `key = value` lines:
//
//     {volume1}
//     [representation]
//     size = 512 512 400
//     datatype = unsigned integer
//     bitsperelement = 16
//     [file1]
//     SkipHeader = 0
//     FileFormat = raw
//     Size = 512 512 400
//     Name = part.vol
//     Datatype = unsigned short
//     BitsPerElement = 16
//     {volumeprimitive12}
//     [geometry]
//     resolution = 0.05 0.05 0.05
//     unit = mm
//
// Keys and section names are case-insensitive and sections may sit in any block. Sizes come
// from [file1] Size or [representation] size, the type from either section's datatype (with
// bitsperelement where the name does not fix the width), the spacing from [geometry]
// resolution in `unit` (mm by default). Where both sections give a value they must agree; a
// key repeated with another value is a contradiction too. The .vol is little-endian unless
// [file1] says `Endian = big`; its size must match exactly. The origin is 0.
#include "sharpct/detail/file_readers.hpp"
#include "sharpct/detail/text.hpp"
#include "sharpct/error.hpp"
#include "sharpct/io/formats.hpp"

#include <cmath>
#include <fstream>
#include <map>
#include <optional>
#include <sstream>

namespace fs = std::filesystem;

namespace sharpct::io {

namespace {

using detail::excerpt;
using detail::formatDouble;
using detail::normalizeWords;
using detail::parseDouble;
using detail::parseInt64;
using detail::splitWhitespace;
using detail::toLower;
using detail::trim;

std::string dimsText(const Index3& d) {
    return std::to_string(d.x) + "," + std::to_string(d.y) + "," + std::to_string(d.z);
}

void checkRawOptions(const std::string& path, const RawOptions& raw) {
    const std::string what = path + ": raw options: ";
    if (raw.dims.x <= 0 || raw.dims.y <= 0 || raw.dims.z <= 0)
        throw ValueError(what + "dimensions (--raw-dims) must be positive, found " +
                         dimsText(raw.dims));
    for (int d = 0; d < 3; ++d) {
        if (!std::isfinite(raw.spacingMm[d]) || !(raw.spacingMm[d] > 0.0))
            throw ValueError(what + "spacing (--raw-spacing) must be positive and finite, found " +
                             formatDouble(raw.spacingMm[d]));
        if (!std::isfinite(raw.originMm[d]))
            throw ValueError(what + "origin must be finite, found " +
                             formatDouble(raw.originMm[d]));
    }
}

// ---------------------------------------------------------------------------------------------
// .vgi

struct VgiEntry {
    int lineNo = 0;
    std::string section;  // as written
    std::string key;      // as written
    std::string value;    // trimmed
};

class VgiHeader {
public:
    explicit VgiHeader(const std::string& path) : mPath(path) { parse(); }

    const VgiEntry* find(const std::string& section, const std::string& key) const {
        const auto s = mEntries.find(section);
        if (s == mEntries.end()) return nullptr;
        const auto k = s->second.find(key);
        return k == s->second.end() ? nullptr : &k->second;
    }

    [[noreturn]] void entryError(const VgiEntry& e, const std::string& what) const {
        throw FormatError(mPath + ": [" + e.section + "] " + e.key + " (line " +
                          std::to_string(e.lineNo) + "): " + what);
    }

    [[noreturn]] void contradiction(const VgiEntry& a, const VgiEntry& b) const {
        throw FormatError(mPath + ": contradictory header: [" + a.section + "] " + a.key +
                          " = " + excerpt(a.value) + " (line " + std::to_string(a.lineNo) +
                          ") but [" + b.section + "] " + b.key + " = " + excerpt(b.value) +
                          " (line " + std::to_string(b.lineNo) + ")");
    }

    const std::map<std::string, std::map<std::string, VgiEntry>>& entries() const {
        return mEntries;
    }

private:
    // Key and section names compare lowercase without blanks ("Bits Per Element").
    static std::string norm(std::string_view s) {
        std::string out;
        for (char c : s)
            if (!std::isspace(static_cast<unsigned char>(c)) && c != '_')
                out += static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
        return out;
    }

    void parse() {
        detail::requireFile(mPath);
        constexpr std::uint64_t kMaxVgiBytes = std::uint64_t{16} << 20;
        if (detail::fileSizeOf(mPath) > kMaxVgiBytes)
            throw FormatError(mPath + ": not a .vgi header (larger than 16 MiB)");
        std::ifstream in(mPath, std::ios::binary);
        if (!in) throw IoError(mPath + ": cannot open");
        std::stringstream buffer;
        buffer << in.rdbuf();
        const std::string text = buffer.str();
        if (text.find('\0') != std::string::npos)
            throw FormatError(mPath + ": not a .vgi header (binary data; expected text with "
                                      "'[section]' and 'key = value' lines)");

        std::istringstream lines(text);
        std::string line, section;
        int lineNo = 0;
        while (std::getline(lines, line)) {
            ++lineNo;
            const std::string t = trim(line);
            if (t.empty() || t[0] == ';' || t[0] == '#' || t.compare(0, 2, "//") == 0) continue;
            if (t.front() == '{' && t.back() == '}') continue;  // block: sections are global
            if (t.front() == '[' && t.back() == ']') {
                section = trim(t.substr(1, t.size() - 2));
                const std::string s = norm(section);
                if (s.size() > 4 && s.compare(0, 4, "file") == 0 && s != "file1" &&
                    s.find_first_not_of("0123456789", 4) == std::string::npos)
                    throw FormatError(mPath + ": line " + std::to_string(lineNo) + ": [" +
                                      section + "]: volumes split over several files are not "
                                                "supported (expected only [file1])");
                continue;
            }
            const std::size_t eq = t.find('=');
            if (eq == std::string::npos) continue;  // free text (descriptions): not ours
            VgiEntry e{lineNo, section, trim(t.substr(0, eq)), trim(t.substr(eq + 1))};
            auto& slot = mEntries[norm(section)];
            const std::string key = norm(e.key);
            const auto it = slot.find(key);
            if (it == slot.end()) {
                slot.emplace(key, std::move(e));
            } else if (normalizeWords(it->second.value) != normalizeWords(e.value)) {
                contradiction(it->second, e);
            }
        }
    }

    std::string mPath;
    std::map<std::string, std::map<std::string, VgiEntry>> mEntries;  // by normalised names
};

Index3 parseDims(const VgiHeader& h, const VgiEntry& e) {
    const std::vector<std::string> t = splitWhitespace(e.value);
    std::int64_t v[3] = {0, 0, 0};
    if (t.size() != 3 || !parseInt64(t[0], v[0]) || !parseInt64(t[1], v[1]) ||
        !parseInt64(t[2], v[2]) || v[0] <= 0 || v[1] <= 0 || v[2] <= 0)
        h.entryError(e, "expected three positive integers, found " + excerpt(e.value));
    return {v[0], v[1], v[2]};
}

std::optional<int> parseBits(const VgiHeader& h, const VgiEntry* e) {
    if (!e) return std::nullopt;
    std::int64_t b = 0;
    if (!parseInt64(e->value, b) || (b != 8 && b != 16 && b != 32 && b != 64))
        h.entryError(*e, "expected 8, 16, 32 or 64, found " + excerpt(e->value));
    return static_cast<int>(b);
}

// The type one section describes, from its datatype and bitsperelement; nullopt where the
// section says nothing about it.
std::optional<ScalarType> sectionType(const VgiHeader& h, const std::string& section) {
    const VgiEntry* fType = h.find(section, "datatype");
    const VgiEntry* fBits = h.find(section, "bitsperelement");
    const std::optional<int> bits = parseBits(h, fBits);
    if (!fType) {
        if (fBits) h.entryError(*fBits, "bitsperelement without a datatype in the same section");
        return std::nullopt;
    }
    const std::string name = normalizeWords(fType->value);
    struct Fixed {
        const char* name;
        ScalarType type;
    };
    static const Fixed kFixed[] = {
        {"unsigned char", ScalarType::UInt8},   {"uchar", ScalarType::UInt8},
        {"uint8", ScalarType::UInt8},           {"unsigned byte", ScalarType::UInt8},
        {"char", ScalarType::Int8},             {"signed char", ScalarType::Int8},
        {"int8", ScalarType::Int8},             {"unsigned short", ScalarType::UInt16},
        {"ushort", ScalarType::UInt16},         {"uint16", ScalarType::UInt16},
        {"short", ScalarType::Int16},           {"signed short", ScalarType::Int16},
        {"int16", ScalarType::Int16},           {"unsigned int", ScalarType::UInt32},
        {"uint", ScalarType::UInt32},           {"uint32", ScalarType::UInt32},
        {"int", ScalarType::Int32},             {"signed int", ScalarType::Int32},
        {"int32", ScalarType::Int32},           {"double", ScalarType::Float64},
        {"float64", ScalarType::Float64},       {"float32", ScalarType::Float32},
    };
    for (const Fixed& f : kFixed) {
        if (name != f.name) continue;
        if (bits && *bits != static_cast<int>(8 * scalarSize(f.type)))
            h.contradiction(*fType, *fBits);
        return f.type;
    }
    // Names whose width bitsperelement gives.
    const bool isFloat = name == "float" || name == "real";
    const bool isUnsigned = name == "unsigned integer" || name == "unsigned";
    const bool isSigned = name == "signed integer" || name == "integer" || name == "signed";
    if (isFloat) {
        if (!bits || *bits == 32) return ScalarType::Float32;
        if (*bits == 64) return ScalarType::Float64;
        h.contradiction(*fType, *fBits);
    }
    if (isUnsigned || isSigned) {
        if (!bits)
            h.entryError(*fType, excerpt(fType->value) + " needs bitsperelement (8, 16 or 32) "
                                                         "in the same section");
        switch (*bits) {
            case 8: return isUnsigned ? ScalarType::UInt8 : ScalarType::Int8;
            case 16: return isUnsigned ? ScalarType::UInt16 : ScalarType::Int16;
            case 32: return isUnsigned ? ScalarType::UInt32 : ScalarType::Int32;
            default:
                h.entryError(*fBits, "unsupported type: 64-bit integers (sharpct reads 8/16/32-"
                                     "bit integers, float and double)");
        }
    }
    h.entryError(*fType, "unsupported data type " + excerpt(fType->value) +
                             " (expected unsigned char, char, unsigned short, short, unsigned "
                             "int, int, float, double, or unsigned/signed integer with "
                             "bitsperelement 8, 16 or 32)");
}

// A length in `unit` as millimetres. Sub-millimetre units divide (500 um -> 0.5 mm exactly,
// which multiplying by 0.001 would not give).
struct Unit {
    double mul = 1.0, div = 1.0;
    double toMm(double v) const { return v * mul / div; }
};

Unit parseUnit(const VgiHeader& h, const VgiEntry* e) {
    if (!e) return {};
    const std::string u = toLower(trim(e->value));
    if (u == "mm" || u == "millimeter" || u == "millimeters" || u.empty()) return {};
    if (u == "um" || u == "\xc2\xb5m" || u == "micron" || u == "microns" || u == "micrometer" ||
        u == "micrometers")
        return {1.0, 1e3};
    if (u == "nm") return {1.0, 1e6};
    if (u == "cm") return {10.0, 1.0};
    if (u == "m") return {1000.0, 1.0};
    h.entryError(*e, "unknown unit " + excerpt(e->value) + " (expected mm, um, cm or m)");
}

}  // namespace

std::unique_ptr<VolumeReader> openRawVolume(const std::string& path, const RawOptions& raw) {
    checkRawOptions(path, raw);
    detail::requireFile(path);
    const std::uint64_t bytes = detail::volumeBytes(path, raw.dims, raw.type);
    detail::checkExactDataSize(path, raw.offsetBytes, bytes,
                               "raw options (" + dimsText(raw.dims) + " " +
                                   scalarTypeName(raw.type) + ", offset " +
                                   std::to_string(raw.offsetBytes) + ") describe");
    VolumeInfo info;
    info.geometry.dims = raw.dims;
    info.geometry.spacingMm = raw.spacingMm;
    info.geometry.originMm = raw.originMm;
    info.type = raw.type;
    info.sourcePath = path;
    info.format = "raw";
    return detail::makeRawFileReader(std::move(info), path, raw.offsetBytes, raw.bigEndian);
}

std::unique_ptr<VolumeReader> openVgiVolume(const std::string& path) {
    const VgiHeader h(path);

    // Sizes.
    const VgiEntry* fSize = h.find("file1", "size");
    const VgiEntry* rSize = h.find("representation", "size");
    if (!fSize && !rSize)
        throw FormatError(path + ": missing the volume size ([file1] Size or [representation] "
                                 "size = X Y Z)");
    const Index3 dims = parseDims(h, fSize ? *fSize : *rSize);
    if (fSize && rSize && parseDims(h, *rSize) != dims) h.contradiction(*rSize, *fSize);

    // Type.
    const std::optional<ScalarType> fType = sectionType(h, "file1");
    const std::optional<ScalarType> rType = sectionType(h, "representation");
    if (!fType && !rType)
        throw FormatError(path + ": missing the data type ([file1] Datatype or "
                                 "[representation] datatype)");
    if (fType && rType && *fType != *rType)
        h.contradiction(*h.find("representation", "datatype"), *h.find("file1", "datatype"));
    const ScalarType type = fType ? *fType : *rType;

    // The data file.
    if (const VgiEntry* f = h.find("file1", "fileformat"))
        if (toLower(f->value) != "raw")
            h.entryError(*f, "unsupported file format " + excerpt(f->value) +
                                 " (sharpct reads raw .vol files)");
    const VgiEntry* fName = h.find("file1", "name");
    if (!fName) fName = h.find("file1", "filename");
    if (!fName || fName->value.empty())
        throw FormatError(path + ": missing [file1] Name (the .vol file holding the data)");
    std::string name = fName->value;
    if (name.size() >= 2 && name.front() == '"' && name.back() == '"')
        name = name.substr(1, name.size() - 2);
    fs::path dataFile(name);
    if (dataFile.is_relative()) dataFile = fs::path(path).parent_path() / dataFile;
    dataFile = dataFile.lexically_normal();

    std::uint64_t offset = 0;
    const VgiEntry* fOffset = nullptr;
    for (const char* key : {"skipheader", "offset", "headersize"}) {
        const VgiEntry* e = h.find("file1", key);
        if (!e) continue;
        std::int64_t v = 0;
        if (!parseInt64(e->value, v) || v < 0)
            h.entryError(*e, "expected a non-negative byte count, found " + excerpt(e->value));
        if (fOffset && static_cast<std::uint64_t>(v) != offset) h.contradiction(*fOffset, *e);
        offset = static_cast<std::uint64_t>(v);
        fOffset = e;
    }
    bool bigEndian = false;
    for (const char* key : {"endian", "byteorder", "endianness"}) {
        const VgiEntry* e = h.find("file1", key);
        if (!e) continue;
        const std::string v = toLower(e->value);
        if (v == "big" || v == "msb" || v == "bigendian" || v == "big endian") bigEndian = true;
        else if (v == "little" || v == "lsb" || v == "littleendian" || v == "little endian")
            bigEndian = false;
        else h.entryError(*e, "expected little or big, found " + excerpt(e->value));
    }

    // Geometry.
    GridGeometry g;
    g.dims = dims;
    const Unit unit = parseUnit(h, h.find("geometry", "unit"));
    if (const VgiEntry* r = h.find("geometry", "resolution")) {
        const std::vector<std::string> t = splitWhitespace(r->value);
        if (t.size() != 3) h.entryError(*r, "expected three spacings, found " + excerpt(r->value));
        for (int d = 0; d < 3; ++d) {
            double s = 0;
            if (!parseDouble(t[d], s) || !std::isfinite(s) || !(s > 0.0))
                h.entryError(*r, "spacings must be positive numbers, found " + excerpt(t[d]));
            g.spacingMm[d] = unit.toMm(s);
        }
    } else {
        detail::warn(path + ": no [geometry] resolution given, using spacing 1");
    }

    VolumeInfo info;
    info.geometry = g;
    info.type = type;
    info.sourcePath = path;
    info.format = "vgi";
    for (const auto& [section, keys] : h.entries()) {
        const auto it = keys.find("isovalue");
        if (it == keys.end()) continue;
        double iso = 0;
        if (!parseDouble(it->second.value, iso) || !std::isfinite(iso))
            h.entryError(it->second, "expected a finite number, found " +
                                         excerpt(it->second.value));
        info.isovalueHint = iso;
    }

    detail::requireFile(dataFile, "data file named by " + path + " [file1] Name");
    detail::checkExactDataSize(dataFile, offset, detail::volumeBytes(path, dims, type),
                               "header " + path + " describes");
    return detail::makeRawFileReader(std::move(info), dataFile, offset, bigEndian);
}

}  // namespace sharpct::io
