#include "sharpct/io/nrrd.hpp"
#include "sharpct/io/output_set.hpp"

#include "sharpct/detail/assert.hpp"
#include "sharpct/detail/bytes.hpp"
#include "sharpct/detail/text.hpp"
#include "sharpct/detail/nrrd_internal.hpp"
#include "sharpct/detail/zstream.hpp"
#include "sharpct/detail/file_readers.hpp"
#include "sharpct/error.hpp"
#include "sharpct/io/reader.hpp"

#include <algorithm>
#include <cctype>
#include <cerrno>
#include <charconv>
#include <climits>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <iostream>
#include <limits>
#include <memory>
#include <new>
#include <string_view>
#include <system_error>
#include <utility>

namespace fs = std::filesystem;

namespace sharpct::io {

namespace {

using Warn = std::function<void(const std::string&)>;

// A header line longer than this is not a header line: it is binary data after a header that
// lacks its blank line, or not a NRRD file at all. Bounding it keeps a broken file from being
// slurped into one std::string.
constexpr std::size_t kMaxHeaderLineBytes = std::size_t{1} << 20;
constexpr std::size_t kMaxHeaderBytes = std::size_t{64} << 20;
// Chunk sizes for streaming: large enough to amortise calls, small enough to stay in cache.
constexpr std::size_t kStreamChunkBytes = std::size_t{1} << 18;
// Largest single read of raw data.
constexpr std::uint64_t kMaxIoChunk = std::uint64_t{1} << 30;

// ---------------------------------------------------------------------------------------------
// Small helpers

[[noreturn]] void formatError(const fs::path& file, const std::string& what) {
    throw FormatError(publicPath(file).string() + ": " + what);
}

[[noreturn]] void ioError(const fs::path& file, const std::string& what) {
    throw IoError(publicPath(file).string() + ": " + what);
}

std::string errnoText(int err) { return std::generic_category().message(err); }

using detail::excerpt;
using detail::formatDouble;
using detail::normalizeWords;
using detail::parseDouble;
using detail::parseInt64;
using detail::splitWhitespace;
using detail::toLower;
using detail::trim;

// Field identifiers come in spelled-out and squeezed forms ("data file" / "datafile",
// "byte skip" / "byteskip"); comparing lowercase without blanks accepts both.
std::string normalizeFieldName(std::string_view s) {
    std::string out;
    for (char c : s)
        if (!std::isspace(static_cast<unsigned char>(c)))
            out += static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
    return out;
}

using detail::hostIsLittleEndian;
using detail::swapBytes;

std::ifstream openForReading(const fs::path& file) {
    std::error_code ec;
    const fs::file_status st = fs::status(file, ec);
    if (ec || !fs::exists(st)) ioError(file, "cannot open: no such file");
    if (fs::is_directory(st)) ioError(file, "cannot open: is a directory, expected a file");
    std::ifstream in(file, std::ios::binary);
    if (!in) ioError(file, "cannot open: " + errnoText(errno));
    return in;
}

std::uint64_t fileSize(const fs::path& file) {
    std::error_code ec;
    const std::uintmax_t n = fs::file_size(file, ec);
    if (ec) ioError(file, "cannot determine the file size: " + ec.message());
    return static_cast<std::uint64_t>(n);
}

// ---------------------------------------------------------------------------------------------
// Header text

struct HeaderLine {
    int lineNo;
    std::string text;
};

struct RawHeader {
    std::string magic;
    std::vector<HeaderLine> lines;  // without comments and the terminating blank line
    std::uint64_t headerBytes = 0;  // up to and including the blank line (or EOF)
    bool endedWithBlankLine = false;
};

// Read one line ('\n'-terminated, a trailing '\r' dropped) of at most maxLen bytes. Returns false
// at end of file with nothing read; `tooLong` is set if the limit was hit before the newline.
bool readLine(std::streambuf& sb, std::string& line, std::size_t maxLen, std::uint64_t& consumed,
              bool& tooLong) {
    line.clear();
    tooLong = false;
    bool any = false;
    for (;;) {
        const int c = sb.sbumpc();
        if (c == std::char_traits<char>::eof()) break;
        any = true;
        ++consumed;
        if (c == '\n') break;
        if (line.size() >= maxLen) {
            tooLong = true;
            break;
        }
        line += static_cast<char>(c);
    }
    if (!line.empty() && line.back() == '\r') line.pop_back();
    return any;
}

RawHeader readRawHeader(const fs::path& file, std::istream& in) {
    RawHeader h;
    std::streambuf& sb = *in.rdbuf();
    std::string line;
    bool tooLong = false;
    if (!readLine(sb, line, 64, h.headerBytes, tooLong))
        formatError(file, "not a NRRD file: expected magic 'NRRD000X' at the start, found an "
                          "empty file");
    if (line.compare(0, 4, "NRRD") != 0 || tooLong)
        formatError(file, "not a NRRD file: expected magic 'NRRD000X' at the start, found " +
                              excerpt(line, 16));
    static const char* const kMagics[] = {"NRRD0001", "NRRD0002", "NRRD0003",
                                          "NRRD0004", "NRRD0005", "NRRD00.01"};
    if (std::find(std::begin(kMagics), std::end(kMagics), trim(line)) == std::end(kMagics))
        formatError(file, "unsupported NRRD version: expected magic NRRD0001 to NRRD0005, "
                          "found " + excerpt(line, 16));
    h.magic = trim(line);

    int lineNo = 1;
    while (readLine(sb, line, kMaxHeaderLineBytes, h.headerBytes, tooLong)) {
        ++lineNo;
        if (tooLong)
            formatError(file, "header line " + std::to_string(lineNo) + " is longer than " +
                                  std::to_string(kMaxHeaderLineBytes) +
                                  " bytes (is the blank line that ends the header missing?)");
        if (h.headerBytes > kMaxHeaderBytes)
            formatError(file, "header is longer than " + std::to_string(kMaxHeaderBytes) +
                                  " bytes (is the blank line that ends the header missing?)");
        if (line.empty()) {
            h.endedWithBlankLine = true;
            break;
        }
        if (line.front() == '#') continue;
        h.lines.push_back({lineNo, line});
    }
    if (in.bad()) ioError(file, "read error in the header: " + errnoText(errno));
    return h;
}

// ---------------------------------------------------------------------------------------------
// Header interpretation

struct FieldEntry {
    int lineNo;
    std::string name;   // as written
    std::string value;  // trimmed description
};

// NRRD escapes exactly two things in keys and values: backslash and newline.
std::string unescapeKeyValue(std::string_view s) {
    std::string out;
    for (std::size_t i = 0; i < s.size(); ++i) {
        if (s[i] == '\\' && i + 1 < s.size() && (s[i + 1] == 'n' || s[i + 1] == '\\')) {
            out += s[i + 1] == 'n' ? '\n' : '\\';
            ++i;
        } else {
            out += s[i];
        }
    }
    return out;
}

std::string escapeKeyValue(std::string_view s) {
    std::string out;
    for (char c : s) {
        if (c == '\\') out += "\\\\";
        else if (c == '\n') out += "\\n";
        else out += c;
    }
    return out;
}

struct TypeInfo {
    bool supported;
    ScalarType type;
};

// Every spelling the NRRD specification allows (Section 5, "type").
bool lookupType(const std::string& name, TypeInfo& info) {
    struct Entry {
        const char* name;
        bool supported;
        ScalarType type;
    };
    static const Entry kTypes[] = {
        {"signed char", true, ScalarType::Int8},
        {"int8", true, ScalarType::Int8},
        {"int8_t", true, ScalarType::Int8},
        {"uchar", true, ScalarType::UInt8},
        {"unsigned char", true, ScalarType::UInt8},
        {"uint8", true, ScalarType::UInt8},
        {"uint8_t", true, ScalarType::UInt8},
        {"short", true, ScalarType::Int16},
        {"short int", true, ScalarType::Int16},
        {"signed short", true, ScalarType::Int16},
        {"signed short int", true, ScalarType::Int16},
        {"int16", true, ScalarType::Int16},
        {"int16_t", true, ScalarType::Int16},
        {"ushort", true, ScalarType::UInt16},
        {"unsigned short", true, ScalarType::UInt16},
        {"unsigned short int", true, ScalarType::UInt16},
        {"uint16", true, ScalarType::UInt16},
        {"uint16_t", true, ScalarType::UInt16},
        {"int", true, ScalarType::Int32},
        {"signed int", true, ScalarType::Int32},
        {"int32", true, ScalarType::Int32},
        {"int32_t", true, ScalarType::Int32},
        {"uint", true, ScalarType::UInt32},
        {"unsigned int", true, ScalarType::UInt32},
        {"uint32", true, ScalarType::UInt32},
        {"uint32_t", true, ScalarType::UInt32},
        {"float", true, ScalarType::Float32},
        {"double", true, ScalarType::Float64},
        {"longlong", false, ScalarType::Float64},
        {"long long", false, ScalarType::Float64},
        {"long long int", false, ScalarType::Float64},
        {"signed long long", false, ScalarType::Float64},
        {"signed long long int", false, ScalarType::Float64},
        {"int64", false, ScalarType::Float64},
        {"int64_t", false, ScalarType::Float64},
        {"ulonglong", false, ScalarType::Float64},
        {"unsigned long long", false, ScalarType::Float64},
        {"unsigned long long int", false, ScalarType::Float64},
        {"uint64", false, ScalarType::Float64},
        {"uint64_t", false, ScalarType::Float64},
        {"block", false, ScalarType::Float64},
    };
    for (const Entry& e : kTypes) {
        if (name == e.name) {
            info = {e.supported, e.type};
            return true;
        }
    }
    return false;
}

const char* nrrdTypeName(ScalarType t) {
    switch (t) {
        case ScalarType::UInt8: return "unsigned char";
        case ScalarType::Int8: return "signed char";
        case ScalarType::UInt16: return "unsigned short";
        case ScalarType::Int16: return "short";
        case ScalarType::UInt32: return "unsigned int";
        case ScalarType::Int32: return "int";
        case ScalarType::Float32: return "float";
        case ScalarType::Float64: return "double";
    }
    return "unknown";
}

int spaceDimensionOf(const std::string& space) {
    static const char* const k3[] = {"right-anterior-superior", "ras", "left-anterior-superior",
                                     "las", "left-posterior-superior", "lps", "scanner-xyz",
                                     "3d-right-handed", "3d-left-handed"};
    static const char* const k4[] = {"right-anterior-superior-time", "rast",
                                     "left-anterior-superior-time", "last",
                                     "left-posterior-superior-time", "lpst", "scanner-xyz-time",
                                     "3d-right-handed-time", "3d-left-handed-time"};
    for (const char* s : k3)
        if (space == s) return 3;
    for (const char* s : k4)
        if (space == s) return 4;
    return 0;
}

class HeaderParser {
public:
    HeaderParser(const fs::path& file, const Warn& warn) : mFile(file), mWarn(warn) {}

    void collect(const RawHeader& raw, NrrdHeader& h) {
        for (const HeaderLine& line : raw.lines) {
            const std::size_t kv = line.text.find(":=");
            std::size_t colon = line.text.find(": ");
            if (colon == std::string::npos && !line.text.empty() && line.text.back() == ':')
                colon = line.text.size() - 1;
            if (kv != std::string::npos && (colon == std::string::npos || kv < colon)) {
                const std::string key = unescapeKeyValue(line.text.substr(0, kv));
                if (key.empty())
                    formatError(mFile, "header line " + std::to_string(line.lineNo) +
                                           ": empty key before ':='");
                h.keyValues[key] = unescapeKeyValue(line.text.substr(kv + 2));
                continue;
            }
            if (colon == std::string::npos || colon == 0)
                formatError(mFile, "header line " + std::to_string(line.lineNo) +
                                       ": expected 'field: description' or 'key:=value', "
                                       "found " + excerpt(line.text));
            FieldEntry entry{line.lineNo, trim(line.text.substr(0, colon)),
                             trim(line.text.substr(colon + 1))};
            const std::string norm = normalizeFieldName(entry.name);
            const auto it = mFields.find(norm);
            if (it != mFields.end())
                formatError(mFile, "field '" + entry.name + "' is given twice (header lines " +
                                       std::to_string(it->second.lineNo) + " and " +
                                       std::to_string(entry.lineNo) + ")");
            h.fields[entry.name] = entry.value;
            mFields.emplace(norm, std::move(entry));
        }
    }

    void interpret(NrrdHeader& h) {
        warnUnknownFields();
        parseType(h);
        parseDimensionAndSizes(h);
        parseEncodingAndEndian(h);
        parseSkips(h);
        parseDataFile(h);
        parseGeometryFields(h);
        deriveGeometry(h);
        checkDataSize(h);
        parseIsovalue(h);
    }

private:
    const FieldEntry* find(const char* normName) const {
        const auto it = mFields.find(normName);
        return it == mFields.end() ? nullptr : &it->second;
    }

    const FieldEntry& require(const char* normName, const char* shownName) const {
        const FieldEntry* f = find(normName);
        if (!f) formatError(mFile, std::string("missing required field '") + shownName + "'");
        return *f;
    }

    [[noreturn]] void fieldError(const FieldEntry& f, const std::string& what) const {
        formatError(mFile, "field '" + f.name + "' (header line " + std::to_string(f.lineNo) +
                               "): " + what);
    }

    void warnUnknownFields() const {
        // Fields of the specification that sharpct does not need; they are kept in
        // NrrdHeader::fields and otherwise ignored without a warning.
        static const char* const kKnown[] = {
            "type", "dimension", "sizes", "encoding", "endian", "datafile", "lineskip",
            "byteskip", "spacings", "space", "spacedimension", "spacedirections",
            "spaceorigin", "spaceunits", "measurementframe", "axismins", "axismaxs", "centers",
            "centerings", "kinds", "labels", "units", "thicknesses", "content", "min", "max",
            "oldmin", "oldmax", "blocksize", "number", "sampleunits"};
        for (const auto& [norm, f] : mFields) {
            if (std::find(std::begin(kKnown), std::end(kKnown), norm) == std::end(kKnown))
                mWarn(mFile.string() + ": unknown field '" + f.name + "' (header line " +
                      std::to_string(f.lineNo) + ") ignored");
        }
    }

    void parseType(NrrdHeader& h) const {
        const FieldEntry& f = require("type", "type");
        h.typeName = f.value;
        TypeInfo info{};
        if (!lookupType(normalizeWords(f.value), info))
            fieldError(f, "unknown type " + excerpt(f.value) +
                              " (expected a NRRD type such as uchar, short, ushort, int, uint, "
                              "float, double)");
        if (!info.supported)
            fieldError(f, "unsupported type " + excerpt(f.value) +
                              " (sharpct reads 8/16/32-bit integers, float and double)");
        h.type = info.type;
    }

    void parseDimensionAndSizes(NrrdHeader& h) const {
        const FieldEntry& fd = require("dimension", "dimension");
        std::int64_t dim = 0;
        if (!parseInt64(fd.value, dim) || dim <= 0 || dim > 16)
            fieldError(fd, "expected a positive integer (at most 16), found " + excerpt(fd.value));
        h.dimension = static_cast<int>(dim);

        const FieldEntry& fSizes = require("sizes", "sizes");
        const std::vector<std::string> tokens = splitWhitespace(fSizes.value);
        if (static_cast<int>(tokens.size()) != h.dimension)
            fieldError(fSizes, "expected " + std::to_string(h.dimension) + " sizes (dimension " +
                               std::to_string(h.dimension) + "), found " +
                               std::to_string(tokens.size()) + ": " + excerpt(fSizes.value));
        for (const std::string& t : tokens) {
            std::int64_t n = 0;
            if (!parseInt64(t, n) || n <= 0)
                fieldError(fSizes, "sizes must be positive integers, found " + excerpt(t));
            h.sizes.push_back(n);
        }

        const bool scalar = h.dimension == 3;
        const bool vector = h.dimension == 4 && h.sizes[0] == 3;
        if (!scalar && !vector)
            formatError(mFile, "unsupported dimension: expected 3 (scalar volume) or 4 with sizes "
                               "'3 nx ny nz' (vector volume), found dimension " +
                                   std::to_string(h.dimension) + " with sizes " +
                                   excerpt(fSizes.value));
        h.components = vector ? 3 : 1;
    }

    void parseEncodingAndEndian(NrrdHeader& h) const {
        const FieldEntry& fe = require("encoding", "encoding");
        h.encodingName = fe.value;
        const std::string enc = toLower(fe.value);
        if (enc == "raw") {
            h.encoding = NrrdEncoding::Raw;
        } else if (enc == "gzip" || enc == "gz") {
            h.encoding = NrrdEncoding::Gzip;
        } else if (enc == "ascii" || enc == "text" || enc == "txt" || enc == "hex" ||
                   enc == "bzip2" || enc == "bz2") {
            fieldError(fe, "unsupported encoding " + excerpt(fe.value) +
                               " (sharpct reads raw and gzip; convert with 'unu save -e raw')");
        } else {
            fieldError(fe, "unknown encoding " + excerpt(fe.value) +
                               " (expected raw, gzip, gz, ascii, text, txt, hex, bzip2 or bz2)");
        }

        if (const FieldEntry* f = find("endian")) {
            const std::string e = toLower(f->value);
            if (e == "little") h.endian = NrrdEndian::Little;
            else if (e == "big") h.endian = NrrdEndian::Big;
            else fieldError(*f, "expected 'little' or 'big', found " + excerpt(f->value));
        } else if (scalarSize(h.type) > 1) {
            formatError(mFile, "missing required field 'endian' (needed for " +
                                   std::to_string(scalarSize(h.type)) + "-byte samples of type " +
                                   excerpt(h.typeName) + ")");
        }
    }

    void parseSkips(NrrdHeader& h) const {
        if (const FieldEntry* f = find("lineskip")) {
            if (!parseInt64(f->value, h.lineSkip) || h.lineSkip < 0)
                fieldError(*f, "expected a non-negative integer, found " + excerpt(f->value));
        }
        if (const FieldEntry* f = find("byteskip")) {
            if (!parseInt64(f->value, h.byteSkip) || h.byteSkip < -1)
                fieldError(*f, "expected a non-negative integer or -1, found " + excerpt(f->value));
            if (h.byteSkip == -1 && h.encoding != NrrdEncoding::Raw)
                fieldError(*f, "byte skip -1 (data at the end of the file) is only allowed with "
                               "raw encoding, found encoding " + excerpt(h.encodingName));
        }
    }

    void parseDataFile(NrrdHeader& h) const {
        h.dataPath = h.headerPath;
        const FieldEntry* f = find("datafile");
        if (!f) return;
        const std::vector<std::string> tokens = splitWhitespace(f->value);
        if (tokens.empty()) fieldError(*f, "expected a file name, found nothing");
        // The multi-file forms: "LIST [<subdim>]" (names follow the header) and
        // "<printf pattern> <min> <max> <step> [<subdim>]".
        if (tokens[0] == "LIST" ||
            (tokens.size() >= 4 && tokens[0].find('%') != std::string::npos))
            fieldError(*f, "multi-file data " + excerpt(f->value) +
                               " is not supported (expected a single data file)");
        fs::path data(f->value);
        if (data.is_relative()) data = h.headerPath.parent_path() / data;
        h.dataPath = data.lexically_normal();
        h.detached = true;
    }

    std::vector<double> parseDoubles(const FieldEntry& f, std::size_t expected,
                                     const char* what) const {
        const std::vector<std::string> tokens = splitWhitespace(f.value);
        if (tokens.size() != expected)
            fieldError(f, "expected " + std::to_string(expected) + " " + what + ", found " +
                              std::to_string(tokens.size()) + ": " + excerpt(f.value));
        std::vector<double> out;
        for (const std::string& t : tokens) {
            double v = 0;
            if (!parseDouble(t, v)) fieldError(f, "expected a number, found " + excerpt(t));
            out.push_back(v);
        }
        return out;
    }

    // `"mm" "mm" "mm"`: the quoted strings of a description; a word without quotes counts as
    // one string (writers that forget the quotes).
    std::vector<std::string> parseQuoted(const FieldEntry& f) const {
        std::vector<std::string> out;
        const std::string& s = f.value;
        for (std::size_t i = 0; i < s.size();) {
            if (std::isspace(static_cast<unsigned char>(s[i]))) {
                ++i;
            } else if (s[i] == '"') {
                const std::size_t close = s.find('"', i + 1);
                if (close == std::string::npos) fieldError(f, "unbalanced '\"' in " + excerpt(s));
                out.push_back(s.substr(i + 1, close - i - 1));
                i = close + 1;
            } else {
                std::size_t e = i;
                while (e < s.size() && !std::isspace(static_cast<unsigned char>(s[e]))) ++e;
                out.push_back(s.substr(i, e - i));
                i = e;
            }
        }
        return out;
    }

    // Parse "(a,b,c)" vectors and "none" from a description; returns one entry per item
    // (empty for "none").
    std::vector<std::vector<double>> parseVectors(const FieldEntry& f) const {
        std::vector<std::vector<double>> out;
        const std::string& s = f.value;
        std::size_t i = 0;
        for (;;) {
            while (i < s.size() && std::isspace(static_cast<unsigned char>(s[i]))) ++i;
            if (i >= s.size()) break;
            if (s[i] == '(') {
                const std::size_t close = s.find(')', i);
                if (close == std::string::npos)
                    fieldError(f, "unbalanced '(' in " + excerpt(s));
                std::vector<double> v;
                std::string_view inner(s.data() + i + 1, close - i - 1);
                std::size_t b = 0;
                for (;;) {
                    const std::size_t comma = inner.find(',', b);
                    const std::string tok = trim(inner.substr(
                        b, comma == std::string_view::npos ? std::string_view::npos : comma - b));
                    double x = 0;
                    if (!parseDouble(tok, x))
                        fieldError(f, "expected a number in a vector, found " + excerpt(tok));
                    v.push_back(x);
                    if (comma == std::string_view::npos) break;
                    b = comma + 1;
                }
                out.push_back(std::move(v));
                i = close + 1;
            } else {
                std::size_t e = i;
                while (e < s.size() && !std::isspace(static_cast<unsigned char>(s[e]))) ++e;
                const std::string tok = s.substr(i, e - i);
                if (toLower(tok) != "none")
                    fieldError(f, "expected '(x,y,z)' vectors or 'none', found " + excerpt(tok));
                out.emplace_back();
                i = e;
            }
        }
        return out;
    }

    void parseGeometryFields(NrrdHeader& h) const {
        const std::size_t dim = static_cast<std::size_t>(h.dimension);
        const FieldEntry* fSpacings = find("spacings");
        const FieldEntry* fDirections = find("spacedirections");
        if (fSpacings && fDirections)
            formatError(mFile, "both 'spacings' (header line " +
                                   std::to_string(fSpacings->lineNo) +
                                   ") and 'space directions' (header line " +
                                   std::to_string(fDirections->lineNo) +
                                   ") are given; the NRRD format allows only one");
        if (fSpacings) h.spacings = parseDoubles(*fSpacings, dim, "spacings");

        if (const FieldEntry* f = find("space")) {
            h.spaceDimension = spaceDimensionOf(toLower(f->value));
            if (h.spaceDimension == 0)
                fieldError(*f, "unknown space " + excerpt(f->value) +
                                   " (expected e.g. left-posterior-superior, RAS, "
                                   "scanner-xyz, 3D-right-handed)");
        }
        if (const FieldEntry* f = find("spacedimension")) {
            std::int64_t n = 0;
            if (!parseInt64(f->value, n) || n <= 0 || n > 16)
                fieldError(*f, "expected a positive integer, found " + excerpt(f->value));
            if (h.spaceDimension != 0 && h.spaceDimension != n)
                fieldError(*f, "space dimension " + std::to_string(n) +
                                   " contradicts field 'space', which implies " +
                                   std::to_string(h.spaceDimension));
            h.spaceDimension = static_cast<int>(n);
        }

        const FieldEntry* fOrigin = find("spaceorigin");
        if ((fDirections || fOrigin) && h.spaceDimension == 0) {
            // The specification wants 'space' or 'space dimension' first; files written by
            // hand often forget it, and the vectors themselves say how long they are.
            const FieldEntry& f = fDirections ? *fDirections : *fOrigin;
            for (const std::vector<double>& v : parseVectors(f))
                if (!v.empty()) {
                    h.spaceDimension = static_cast<int>(v.size());
                    break;
                }
        }
        const std::size_t sdim = static_cast<std::size_t>(h.spaceDimension);
        if (fDirections) {
            h.spaceDirections = parseVectors(*fDirections);
            if (h.spaceDirections.size() != dim)
                fieldError(*fDirections, "expected " + std::to_string(dim) +
                                             " entries (one per axis), found " +
                                             std::to_string(h.spaceDirections.size()));
            for (const std::vector<double>& v : h.spaceDirections)
                if (!v.empty() && v.size() != sdim)
                    fieldError(*fDirections, "expected vectors of " + std::to_string(sdim) +
                                                 " components (space dimension), found one "
                                                 "with " + std::to_string(v.size()));
        }
        if (fOrigin) {
            const std::vector<std::vector<double>> v = parseVectors(*fOrigin);
            if (v.size() != 1 || v[0].size() != sdim)
                fieldError(*fOrigin, "expected one vector of " + std::to_string(sdim) +
                                         " components, found " + excerpt(fOrigin->value));
            h.spaceOrigin = v[0];
        }
        if (const FieldEntry* f = find("spaceunits")) {
            h.spaceUnits = parseQuoted(*f);
            if (h.spaceUnits.size() != sdim)
                fieldError(*f, "expected " + std::to_string(sdim) +
                                   " units (space dimension), found " +
                                   std::to_string(h.spaceUnits.size()) + ": " + excerpt(f->value));
        }
        if (const FieldEntry* f = find("units")) {
            h.units = parseQuoted(*f);
            if (h.units.size() != dim)
                fieldError(*f, "expected " + std::to_string(dim) + " units (one per axis), found " +
                                   std::to_string(h.units.size()) + ": " + excerpt(f->value));
        }
        if (const FieldEntry* f = find("axismins")) h.axisMins = parseDoubles(*f, dim, "values");
        const FieldEntry* fCenters = find("centers");
        if (!fCenters) fCenters = find("centerings");
        if (fCenters) {
            h.centers = splitWhitespace(fCenters->value);
            if (h.centers.size() != dim)
                fieldError(*fCenters, "expected " + std::to_string(dim) + " entries, found " +
                                          std::to_string(h.centers.size()));
        }
        if (const FieldEntry* f = find("kinds")) {
            h.kinds = splitWhitespace(f->value);
            if (h.kinds.size() != dim)
                fieldError(*f, "expected " + std::to_string(dim) + " entries, found " +
                                   std::to_string(h.kinds.size()));
        }
    }

    // Millimetres per unit of `units[i]`, for i < n: 1 where the field is absent; an empty
    // unit is taken as mm with a warning; an unknown one is an error (a wrong scale would move
    // every feature). Entries before `first` (a vector axis) are not lengths and are skipped.
    std::vector<double> unitScales(const std::vector<std::string>& units, std::size_t n,
                                   const char* field, std::size_t first = 0) const {
        std::vector<double> scale(n, 1.0);
        for (std::size_t i = first; i < units.size() && i < n; ++i) {
            const std::string u = trim(units[i]);
            if (u.empty() || u == "???") {
                mWarn(mFile.string() + ": " + field + " of axis " + std::to_string(i) +
                      " is not given; assuming mm");
                continue;
            }
            scale[i] = detail::millimetresPerUnit(u);
            if (scale[i] == 0.0)
                formatError(mFile, std::string(field) + ": unknown unit " + excerpt(u) +
                                       " (expected mm, um, nm, cm, m or in)");
        }
        return scale;
    }

    void deriveGeometry(NrrdHeader& h) const {
        const int first = h.dimension - 3;  // first spatial axis: 0, or 1 after the vector axis
        GridGeometry& g = h.geometry;
        g.dims = {h.sizes[first], h.sizes[first + 1], h.sizes[first + 2]};
        const std::string file = mFile.string();
        const std::vector<double> spaceMm =
            unitScales(h.spaceUnits, static_cast<std::size_t>(h.spaceDimension), "space units");
        const std::vector<double> axisMm =
            unitScales(h.units, static_cast<std::size_t>(h.dimension), "units",
                       static_cast<std::size_t>(first));

        // The orientation is kept when every spatial axis has a finite 3-D direction.
        bool oriented = !h.spaceDirections.empty() && h.spaceDimension == 3;
        if (h.spaceDirections.empty() && h.spacings.empty())
            mWarn(file + ": no spacing given, using 1");
        for (int d = 0; d < 3; ++d) {
            const int axis = first + d;
            const std::string axisName = "axis " + std::to_string(axis);
            double s = 1.0;
            if (!h.spaceDirections.empty()) {
                std::vector<double> v = h.spaceDirections[axis];
                for (std::size_t c = 0; c < v.size() && c < spaceMm.size(); ++c) v[c] *= spaceMm[c];
                double norm2 = 0.0;
                bool finite = !v.empty();
                double largest = 0.0;  // lengths scaled by it: 1e200 stays 1e200, not inf
                for (double x : v) {
                    finite = finite && std::isfinite(x);
                    largest = std::max(largest, std::fabs(x));
                }
                if (finite && largest > 0.0)
                    for (double x : v) norm2 += (x / largest) * (x / largest);
                if (!finite) {
                    mWarn(file + ": space direction of " + axisName +
                          (v.empty() ? " is 'none'" : " is not finite") + ", using spacing 1");
                    oriented = false;
                } else {
                    s = largest * std::sqrt(norm2);
                    if (!(s > 0.0))
                        formatError(file, "space direction of " + axisName +
                                              " has zero length (expected a positive spacing)");
                    if (oriented)
                        for (int c = 0; c < 3; ++c)
                            g.directions[d][c] = (v[c] / largest) / std::sqrt(norm2);
                }
            } else if (!h.spacings.empty()) {
                const double x = h.spacings[axis];
                if (std::isnan(x)) {
                    mWarn(file + ": spacing of " + axisName + " is nan, using 1");
                } else if (!std::isfinite(x) || x <= 0.0) {
                    formatError(file, "spacing of " + axisName +
                                          " must be positive and finite, found " +
                                          formatDouble(x));
                } else {
                    s = x * axisMm[axis];
                }
            }
            g.spacingMm[d] = s;
        }
        if (oriented) {
            // Axis-aligned directions come out exactly (1, 0, 0): the identity stays the
            // identity, so its outputs are those of a plain grid.
            checkDirections(g, file, "space directions");
        } else {
            g.directions = GridGeometry{}.directions;
            if (!h.spaceDirections.empty() && h.spaceDimension != 3)
                mWarn(file + ": space directions of a " + std::to_string(h.spaceDimension) +
                      "-D space; sharpct keeps their lengths as the spacing and drops the "
                      "orientation");
        }

        g.originMm = {0.0, 0.0, 0.0};
        if (!h.spaceOrigin.empty()) {
            for (double x : h.spaceOrigin)
                if (!std::isfinite(x))
                    formatError(file, "space origin must be finite, found a component " +
                                          formatDouble(x));
            for (std::size_t d = 0; d < 3 && d < h.spaceOrigin.size(); ++d)
                g.originMm[d] = h.spaceOrigin[d] * spaceMm[d];
        } else if (!h.axisMins.empty()) {
            for (int d = 0; d < 3; ++d) {
                const int axis = first + d;
                const double m = h.axisMins[axis] * axisMm[axis];
                if (!std::isfinite(m)) continue;
                // Axis mins is the edge of the first cell for cell-centred axes, while
                // GridGeometry's origin is the first sample.
                const bool cell = !h.centers.empty() && toLower(h.centers[axis]) == "cell";
                g.originMm[d] = m + (cell ? 0.5 * g.spacingMm[d] : 0.0);
            }
        }
    }

    void parseIsovalue(NrrdHeader& h) const {
        const auto it = h.keyValues.find("isovalue");
        if (it == h.keyValues.end()) return;
        double iso = 0;
        if (!parseDouble(trim(it->second), iso) || !std::isfinite(iso))
            formatError(mFile, "key 'isovalue': expected a finite number, found " +
                                   excerpt(it->second));
        h.isovalue = iso;
    }

    void checkDataSize(const NrrdHeader& h) const {
        std::uint64_t n = scalarSize(h.type);
        for (Index s : h.sizes) {
            const auto u = static_cast<std::uint64_t>(s);
            if (n > std::numeric_limits<std::uint64_t>::max() / u ||
                n * u > static_cast<std::uint64_t>(std::numeric_limits<std::int64_t>::max()))
                formatError(mFile, "sizes describe more data than can be addressed");
            n *= u;
        }
    }

    const fs::path& mFile;
    const Warn& mWarn;
    std::map<std::string, FieldEntry> mFields;  // by normalised name
};

Warn effectiveSink(const NrrdReadOptions& options) {
    if (options.warn) return options.warn;
    return [](const std::string& msg) { detail::warn(msg); };
}

NrrdHeader parseHeader(const fs::path& path, std::istream& in, const Warn& warn) {
    const RawHeader raw = readRawHeader(path, in);
    NrrdHeader h;
    h.headerPath = path;
    h.magic = raw.magic;
    HeaderParser parser(path, warn);
    parser.collect(raw, h);
    parser.interpret(h);
    if (!h.detached && !raw.endedWithBlankLine)
        formatError(path, "header does not end with a blank line and names no 'data file' "
                          "(expected the data after a blank line)");
    h.dataOffset = h.detached ? 0 : raw.headerBytes;
    return h;
}

// ---------------------------------------------------------------------------------------------
// Data

std::string bytesText(std::uint64_t n) { return std::to_string(n) + " bytes"; }

// Skip `lines` newline-terminated lines at the current position; returns the bytes skipped.
std::uint64_t skipLines(const fs::path& file, std::istream& in, std::int64_t lines) {
    std::uint64_t skipped = 0;
    std::streambuf& sb = *in.rdbuf();
    for (std::int64_t l = 0; l < lines; ++l) {
        for (;;) {
            const int c = sb.sbumpc();
            if (c == std::char_traits<char>::eof())
                formatError(file, "line skip " + std::to_string(lines) + ": the data file ends "
                                  "after " + std::to_string(l) + " lines");
            ++skipped;
            if (c == '\n') break;
        }
    }
    return skipped;
}

// Where the raw data start, after checking that the file holds exactly the announced amount
// (at least that much for byte skip -1). Runs before the volume is allocated, so a header
// that lies about huge sizes fails here instead of exhausting memory.
std::uint64_t rawDataStart(const NrrdHeader& h, std::uint64_t pos) {
    const fs::path& file = h.dataPath;
    const std::uint64_t expected = h.dataBytes();
    const std::uint64_t size = fileSize(file);
    if (h.byteSkip == -1) {
        const std::uint64_t avail = size > pos ? size - pos : 0;
        if (avail < expected)
            formatError(file, "truncated data: header says " + bytesText(expected) +
                                  " of data, file has " + bytesText(avail));
        return size - expected;
    }
    const std::uint64_t start = pos + static_cast<std::uint64_t>(h.byteSkip);
    const std::uint64_t avail = size > start ? size - start : 0;
    if (avail < expected)
        formatError(file, "truncated data: header says " + bytesText(expected) +
                              " of data, file has " + bytesText(avail) +
                              (h.byteSkip > 0
                                   ? " after skipping " + std::to_string(h.byteSkip) + " bytes"
                                   : std::string()));
    if (avail > expected)
        formatError(file, "header says " + bytesText(expected) + " of data, file has " +
                              bytesText(avail) +
                              " (do the sizes or type in the header match the data?)");
    return start;
}

void readRaw(const NrrdHeader& h, std::ifstream& in, std::uint64_t start, std::byte* dst) {
    const std::uint64_t expected = h.dataBytes();
    in.clear();
    in.seekg(static_cast<std::streamoff>(start));
    std::uint64_t done = 0;
    while (done < expected) {
        const std::uint64_t n = std::min<std::uint64_t>(expected - done, kMaxIoChunk);
        in.read(reinterpret_cast<char*>(dst + done), static_cast<std::streamsize>(n));
        const auto got = static_cast<std::uint64_t>(in.gcount());
        done += got;
        if (got < n)
            ioError(h.dataPath, "read failed after " + bytesText(done) + " of " +
                                    bytesText(expected) + ": " + errnoText(errno));
    }
}

// The gzip inflater of detail/zstream.hpp, with readNrrd's message for a truncated file.
class GzipReader {
public:
    GzipReader(const fs::path& file, std::istream& in, std::uint64_t expected)
        : mFile(file), mExpected(expected),
          mInflater(file.string(), in, detail::ZFormat::Gzip, expected) {}

    /// Fill dst with n bytes; returns fewer only where the stream ended.
    std::uint64_t read(std::byte* dst, std::uint64_t n) {
        const std::uint64_t got = mInflater.read(dst, n);
        if (mInflater.truncated())
            formatError(mFile, "gzip stream ends early (truncated file?): header says " +
                                   bytesText(mExpected) + " of data, stream holds " +
                                   bytesText(mInflater.totalOut()) + " before the file ends");
        return got;
    }

private:
    const fs::path& mFile;
    std::uint64_t mExpected;
    detail::Inflater mInflater;
};

void readGzip(const NrrdHeader& h, std::ifstream& in, std::uint64_t pos, std::byte* dst) {
    const fs::path& file = h.dataPath;
    const std::uint64_t expected = h.dataBytes();
    in.clear();
    in.seekg(static_cast<std::streamoff>(pos));
    const auto skip = static_cast<std::uint64_t>(h.byteSkip);
    GzipReader gz(file, in, skip + expected);
    std::vector<std::byte> scratch(kStreamChunkBytes);

    // For compressed data, byte skip counts decompressed bytes (as in teem).
    std::uint64_t skipped = 0;
    while (skipped < skip) {
        const std::uint64_t n = std::min<std::uint64_t>(skip - skipped, scratch.size());
        const std::uint64_t got = gz.read(scratch.data(), n);
        skipped += got;
        if (got < n)
            formatError(file, "gzip stream ends early: byte skip " + std::to_string(skip) +
                                  " but the stream holds only " + bytesText(skipped));
    }
    const std::uint64_t got = gz.read(dst, expected);
    if (got < expected)
        formatError(file, "gzip stream ends early: header says " + bytesText(expected) +
                              " of data, stream holds " + bytesText(got) +
                              (skip ? " after the byte skip" : ""));
    // Drain to the end: this is what verifies the CRC, and it catches headers that announce
    // less data than the stream holds.
    std::uint64_t extra = 0;
    for (;;) {
        const std::uint64_t n = gz.read(scratch.data(), scratch.size());
        extra += n;
        if (n < scratch.size()) break;
    }
    if (extra > 0)
        formatError(file, "header says " + bytesText(expected) + " of data, gzip stream holds " +
                              bytesText(expected + extra) +
                              " (do the sizes or type in the header match the data?)");
}

template <class T>
void checkFiniteSamples(const Volume& v, const fs::path& file) {
    if constexpr (std::is_floating_point_v<T>) {
        const T* p = v.data<T>();
        const std::size_t n = v.byteCount() / sizeof(T);
        for (std::size_t e = 0; e < n; ++e) {
            if (std::isfinite(p[e])) continue;
            const auto comps = static_cast<std::size_t>(v.components());
            const std::size_t voxel = e / comps;
            const auto nx = static_cast<std::size_t>(v.dims().x);
            const auto ny = static_cast<std::size_t>(v.dims().y);
            std::string where = "voxel (" + std::to_string(voxel % nx) + "," +
                                std::to_string((voxel / nx) % ny) + "," +
                                std::to_string(voxel / (nx * ny)) + ")";
            if (comps > 1) where += " component " + std::to_string(e % comps);
            formatError(file, "sample at " + where + " is " +
                                  (std::isnan(p[e]) ? "NaN" : "infinite") +
                                  " (expected finite " + scalarTypeName(v.scalarType()) +
                                  " samples)");
        }
    }
}

}  // namespace

// ---------------------------------------------------------------------------------------------
// Public API

std::uint64_t NrrdHeader::dataBytes() const {
    std::uint64_t n = scalarSize(type);
    for (Index s : sizes) n *= static_cast<std::uint64_t>(s);
    return n;
}

NrrdHeader readNrrdHeader(const fs::path& path, const NrrdReadOptions& options) {
    std::ifstream in = openForReading(path);
    return parseHeader(path, in, effectiveSink(options));
}

Volume readNrrd(const fs::path& path, const NrrdReadOptions& options) {
    const Warn warn = effectiveSink(options);
    std::ifstream headerIn = openForReading(path);
    const NrrdHeader h = parseHeader(path, headerIn, warn);

    std::ifstream detachedIn;
    std::ifstream* in = &headerIn;
    if (h.detached) {
        headerIn.close();
        detachedIn = openForReading(h.dataPath);
        in = &detachedIn;
    }
    in->clear();
    in->seekg(static_cast<std::streamoff>(h.dataOffset));
    const std::uint64_t pos = h.dataOffset + skipLines(h.dataPath, *in, h.lineSkip);

    // A header that lies about its sizes is caught before this allocation: a raw one by the
    // file's size, a gzip one by the most its stream can inflate to; a failed allocation
    // becomes a message.
    const std::uint64_t rawStart = h.encoding == NrrdEncoding::Raw ? rawDataStart(h, pos) : 0;
    if (h.encoding == NrrdEncoding::Gzip) {
        std::error_code ec;
        const std::uintmax_t fileBytes = fs::file_size(h.dataPath, ec);
        if (!ec) detail::checkInflatedSize(h.dataPath.string(), fileBytes > pos ? fileBytes - pos : 0,
                                           h.dataBytes() + static_cast<std::uint64_t>(std::max<std::int64_t>(h.byteSkip, 0)));
    }
    Volume volume;
    try {
        volume = Volume(h.geometry, h.type, h.components);
    } catch (const std::bad_alloc&) {
        ioError(path, "cannot allocate " + bytesText(h.dataBytes()) + " for the volume");
    }
    SHARPCT_ASSERT(volume.byteCount() == h.dataBytes());

    if (h.encoding == NrrdEncoding::Raw) readRaw(h, *in, rawStart, volume.bytes());
    else readGzip(h, *in, pos, volume.bytes());

    const std::size_t size = scalarSize(h.type);
    const NrrdEndian fileOrder = h.endian.value_or(NrrdEndian::Little);
    const NrrdEndian hostOrder = hostIsLittleEndian() ? NrrdEndian::Little : NrrdEndian::Big;
    if (size > 1 && fileOrder != hostOrder)
        swapBytes(volume.bytes(), volume.byteCount() / size, size);

    if (options.rejectNonFinite)
        visitScalarType(h.type, [&](auto tag) {
            checkFiniteSamples<decltype(tag)>(volume, h.dataPath);
            return 0;
        });

    volume.sourcePath = path.string();
    volume.keyValues = h.keyValues;
    volume.isovalueHint = h.isovalue;
    return volume;
}

// ---------------------------------------------------------------------------------------------
// Writing

namespace {

class DataWriter {
public:
    DataWriter(const fs::path& file, std::ofstream& out, const NrrdWriteOptions& options)
        : mFile(file), mOut(out) {
        if (options.encoding == NrrdEncoding::Gzip)
            mDeflater = std::make_unique<detail::Deflater>(file.string(), out,
                                                           detail::ZFormat::Gzip,
                                                           options.gzipLevel);
    }

    void write(const std::byte* p, std::size_t n) {
        if (mDeflater) {
            mDeflater->write(p, n);
            return;
        }
        mOut.write(reinterpret_cast<const char*>(p), static_cast<std::streamsize>(n));
        checkStream();
    }

    void finish() {
        if (mDeflater) mDeflater->finish();
        mOut.flush();
        checkStream();
    }

private:
    void checkStream() {
        if (!mOut) ioError(mFile, "write failed: " + errnoText(errno));
    }

    const fs::path& mFile;
    std::ofstream& mOut;
    std::unique_ptr<detail::Deflater> mDeflater;
};

}  // namespace

void writeNrrd(const fs::path& path, const Volume& volume, const NrrdWriteOptions& options) {
    const std::string file = path.string();
    if (volume.empty()) throw ValueError("writeNrrd " + file + ": the volume is empty");
    if (volume.components() != 1 && volume.components() != 3)
        throw ValueError("writeNrrd " + file + ": expected 1 or 3 components per voxel, found " +
                         std::to_string(volume.components()));
    if (options.gzipLevel < 0 || options.gzipLevel > 9)
        throw ValueError("writeNrrd " + file + ": gzip level must be 0 to 9, found " +
                         std::to_string(options.gzipLevel));
    const GridGeometry& g = volume.geometry();
    for (int d = 0; d < 3; ++d) {
        if (!std::isfinite(g.spacingMm[d]) || !(g.spacingMm[d] > 0.0))
            throw ValueError("writeNrrd " + file + ": spacing must be positive and finite, found " +
                             formatDouble(g.spacingMm[d]) + " on axis " + std::to_string(d));
        if (!std::isfinite(g.originMm[d]))
            throw ValueError("writeNrrd " + file + ": origin must be finite");
    }
    if (volume.isovalueHint && !std::isfinite(*volume.isovalueHint))
        throw ValueError("writeNrrd " + file + ": isovalue hint must be finite");
    for (const auto& [key, value] : volume.keyValues) detail::checkNrrdKeyValue(key, value);

    detail::NrrdHeaderSpec spec;
    spec.geometry = g;
    spec.type = volume.scalarType();
    spec.components = volume.components();
    spec.keyValues = volume.keyValues;
    spec.isovalue = volume.isovalueHint;
    spec.gzip = options.encoding == NrrdEncoding::Gzip;
    const std::string hdr = detail::nrrdHeaderText(spec);
    const std::size_t size = scalarSize(volume.scalarType());

    std::ofstream out(path, std::ios::binary | std::ios::trunc);
    if (!out) ioError(path, "cannot create: " + errnoText(errno));
    out.write(hdr.data(), static_cast<std::streamsize>(hdr.size()));
    if (!out) ioError(path, "write failed: " + errnoText(errno));

    DataWriter writer(path, out, options);
    const std::byte* data = volume.bytes();
    const std::size_t total = volume.byteCount();
    if (size == 1 || hostIsLittleEndian()) {
        writer.write(data, total);
    } else {
        // Big-endian host: swap through a small buffer instead of a second full copy.
        std::vector<std::byte> buf(kStreamChunkBytes - kStreamChunkBytes % size);
        for (std::size_t done = 0; done < total; done += buf.size()) {
            const std::size_t n = std::min(buf.size(), total - done);
            std::memcpy(buf.data(), data + done, n);
            swapBytes(buf.data(), n / size, size);
            writer.write(buf.data(), n);
        }
    }
    writer.finish();
    out.close();
    if (!out) ioError(path, "write failed on close: " + errnoText(errno));
}

}  // namespace sharpct::io

// ---------------------------------------------------------------------------------------------
// Internals shared with the brick reader and the slab writers (detail/nrrd_internal.hpp)

namespace sharpct::detail {

std::uint64_t nrrdSkipLines(const fs::path& file, std::istream& in, std::int64_t lines) {
    return io::skipLines(file, in, lines);
}

std::uint64_t nrrdRawDataStart(const io::NrrdHeader& h, std::uint64_t pos) {
    return io::rawDataStart(h, pos);
}

void checkNrrdKeyValue(const std::string& key, const std::string& value) {
    if (key.empty()) throw ValueError("NRRD key/value: empty key");
    if (key.front() == '#')
        throw ValueError("NRRD key '" + key + "' starts with '#' (it would read as a comment)");
    if (key.find(":=") != std::string::npos)
        throw ValueError("NRRD key '" + key + "' contains ':=', which the format forbids");
    if (key.find('\r') != std::string::npos || value.find('\r') != std::string::npos)
        throw ValueError("NRRD key/value '" + key + "' contains a carriage return");
}

std::string nrrdHeaderText(const NrrdHeaderSpec& spec) {
    using io::escapeKeyValue;
    using io::formatDouble;
    const GridGeometry& g = spec.geometry;
    const bool vector = spec.components == 3;
    std::string hdr = "NRRD0004\n";
    hdr += "# Complete NRRD file format specification at:\n";
    hdr += "# http://teem.sourceforge.net/nrrd/format.html\n";
    hdr += std::string("type: ") + io::nrrdTypeName(spec.type) + "\n";
    hdr += vector ? "dimension: 4\n" : "dimension: 3\n";
    hdr += "space dimension: 3\n";
    hdr += "sizes:";
    if (vector) hdr += " 3";
    for (int d = 0; d < 3; ++d) hdr += " " + std::to_string(g.dims[d]);
    hdr += "\nspace directions:";
    if (vector) hdr += " none";
    if (g.axisAligned()) {  // exact zeros, as every reader expects of a plain grid
        hdr += " (" + formatDouble(g.spacingMm[0]) + ",0,0)";
        hdr += " (0," + formatDouble(g.spacingMm[1]) + ",0)";
        hdr += " (0,0," + formatDouble(g.spacingMm[2]) + ")\n";
    } else {
        for (int d = 0; d < 3; ++d) {
            const Vec3d& u = g.directions[d];
            const double s = g.spacingMm[d];
            hdr += " (" + formatDouble(u[0] * s) + "," + formatDouble(u[1] * s) + "," +
                   formatDouble(u[2] * s) + ")";
        }
        hdr += "\n";
    }
    hdr += "space units: \"mm\" \"mm\" \"mm\"\n";
    hdr += vector ? "kinds: vector domain domain domain\n" : "kinds: domain domain domain\n";
    if (scalarSize(spec.type) > 1) hdr += "endian: little\n";
    hdr += spec.gzip ? "encoding: gzip\n" : "encoding: raw\n";
    hdr += "space origin: (" + formatDouble(g.originMm[0]) + "," + formatDouble(g.originMm[1]) +
           "," + formatDouble(g.originMm[2]) + ")\n";
    if (!spec.dataFile.empty()) hdr += "data file: " + spec.dataFile + "\n";
    for (const auto& [key, value] : spec.keyValues) {
        if (key == "isovalue" && spec.isovalue) continue;
        hdr += escapeKeyValue(key) + ":=" + escapeKeyValue(value) + "\n";
    }
    if (spec.isovalue) hdr += "isovalue:=" + formatDouble(*spec.isovalue) + "\n";
    hdr += "\n";
    return hdr;
}

}  // namespace sharpct::detail
