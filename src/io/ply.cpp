#include "sharpct/io/ply.hpp"
#include "sharpct/io/output_set.hpp"

#include "sharpct/detail/bytes.hpp"
#include "sharpct/error.hpp"

#include <algorithm>
#include <array>
#include <cerrno>
#include <cstring>
#include <fstream>
#include <limits>
#include <optional>
#include <sstream>
#include <stdexcept>
#include <system_error>
#include <utility>

namespace sharpct::io {

namespace fs = std::filesystem;

namespace {

constexpr std::size_t kBufferBytes = std::size_t{1} << 20;

std::string errnoText(int err) { return std::error_code(err, std::generic_category()).message(); }

using detail::putF32;
using detail::putI32;
using detail::putU8;

std::string header(const std::string& comment, long& countOffset) {
    std::string h = "ply\nformat binary_little_endian 1.0\n";
    if (!comment.empty()) {
        std::istringstream lines(comment);
        std::string line;
        while (std::getline(lines, line)) {
            if (!line.empty() && line.back() == '\r') line.pop_back();
            h += "comment " + line + "\n";
        }
    }
    h += "element vertex ";
    countOffset = static_cast<long>(h.size());
    h += std::string(kPlyCountDigits, '0') + "\n";
    h +=
        "property float x\n"
        "property float y\n"
        "property float z\n"
        "property uchar type\n"
        "property float dx\n"
        "property float dy\n"
        "property float dz\n"
        "property int cube_i\n"
        "property int cube_j\n"
        "property int cube_k\n"
        "property uchar gradients\n"
        "end_header\n";
    return h;
}

std::int32_t cubeIndex(const fs::path& path, Index v) {
    if (v < std::numeric_limits<std::int32_t>::min() ||
        v > std::numeric_limits<std::int32_t>::max())
        throw ValueError("cube index " + std::to_string(v) + " does not fit the int property of '" +
                         path.string() + "'");
    return static_cast<std::int32_t>(v);
}

}  // namespace

PlyPointWriter::PlyPointWriter(const fs::path& path, const std::string& comment)
    : mPath(path), mBuffer(kBufferBytes) {
    mFile = std::fopen(path.c_str(), "wb");
    if (!mFile) {
        const int err = errno;
        throw IoError("cannot create PLY file '" + publicPath(path).string() + "': " + errnoText(err));
    }
    const std::string h = header(comment, mCountOffset);
    if (std::fwrite(h.data(), 1, h.size(), mFile) != h.size()) {
        const int err = errno;
        std::fclose(mFile);
        mFile = nullptr;
        throw IoError("cannot write PLY header to '" + publicPath(path).string() + "': " + errnoText(err));
    }
}

PlyPointWriter::~PlyPointWriter() {
    try {
        close();
    } catch (...) {
        // Destructors must not throw; a caller that cares about the result calls close().
    }
}

PlyPointWriter::PlyPointWriter(PlyPointWriter&& other) noexcept
    : mPath(std::move(other.mPath)),
      mFile(std::exchange(other.mFile, nullptr)),
      mBuffer(std::move(other.mBuffer)),
      mFill(std::exchange(other.mFill, 0)),
      mCountOffset(other.mCountOffset),
      mCount(std::exchange(other.mCount, 0)) {}

PlyPointWriter& PlyPointWriter::operator=(PlyPointWriter&& other) noexcept {
    if (this != &other) {
        try {
            close();
        } catch (...) {
        }
        mPath = std::move(other.mPath);
        mFile = std::exchange(other.mFile, nullptr);
        mBuffer = std::move(other.mBuffer);
        mFill = std::exchange(other.mFill, 0);
        mCountOffset = other.mCountOffset;
        mCount = std::exchange(other.mCount, 0);
    }
    return *this;
}

void PlyPointWriter::write(const IsoVertex& v) { write(&v, 1); }

void PlyPointWriter::write(const IsoVertex* first, std::size_t n) {
    if (!mFile)
        throw std::logic_error("PlyPointWriter::write after close() of '" + mPath.string() + "'");
    for (std::size_t i = 0; i < n; ++i) {
        if (mBuffer.size() - mFill < kPlyVertexBytes) flushBuffer();
        const IsoVertex& v = first[i];
        if (v.meshOnly()) continue;
        // Convert the cube first: a ValueError must not leave half a record in the buffer.
        const std::int32_t ci = cubeIndex(mPath, v.cube.x);
        const std::int32_t cj = cubeIndex(mPath, v.cube.y);
        const std::int32_t ck = cubeIndex(mPath, v.cube.z);
        unsigned char* p = mBuffer.data() + mFill;
        p = putF32(p, static_cast<float>(v.positionMm[0]));
        p = putF32(p, static_cast<float>(v.positionMm[1]));
        p = putF32(p, static_cast<float>(v.positionMm[2]));
        p = putU8(p, static_cast<std::uint8_t>(v.type));
        p = putF32(p, v.direction[0]);
        p = putF32(p, v.direction[1]);
        p = putF32(p, v.direction[2]);
        p = putI32(p, ci);
        p = putI32(p, cj);
        p = putI32(p, ck);
        putU8(p, v.selectedCount);
        mFill += kPlyVertexBytes;
        ++mCount;
    }
}

void PlyPointWriter::appendRecordsOf(const std::filesystem::path& ply) {
    if (!mFile)
        throw std::logic_error("PlyPointWriter::appendRecordsOf after close() of '" + mPath.string() + "'");
    std::FILE* in = std::fopen(ply.c_str(), "rb");
    if (!in) {
        const int err = errno;
        throw IoError("cannot open PLY file '" + ply.string() + "': " + errnoText(err));
    }
    struct Closer {
        std::FILE* f;
        ~Closer() { std::fclose(f); }
    } closer{in};
    // The header is the writer's for some comment: read it line by line up to end_header and
    // compare it with the one header() makes for the comment lines found.
    std::string text, comment, line, digits;
    std::uint64_t count = 0;
    bool counted = false;
    for (int c; (c = std::fgetc(in)) != EOF;) {
        text.push_back(static_cast<char>(c));
        if (c != '\n') {
            line.push_back(static_cast<char>(c));
            if (line.size() > 4096) break;
            continue;
        }
        if (line.rfind("comment ", 0) == 0) comment += (comment.empty() ? "" : "\n") + line.substr(8);
        if (line.rfind("element vertex ", 0) == 0) {
            digits = line.substr(15);
            counted = digits.size() == static_cast<std::size_t>(kPlyCountDigits) &&
                      digits.find_first_not_of("0123456789") == std::string::npos;
            if (counted) count = std::stoull(digits);
        }
        if (line == "end_header") break;
        line.clear();
    }
    long countOffset = 0;
    std::string expected = header(comment, countOffset);
    if (counted) expected.replace(static_cast<std::size_t>(countOffset), digits.size(), digits);
    if (!counted || text != expected)
        throw FormatError("PLY file '" + ply.string() + "': not a vertex file written by sharpct");
    for (std::uint64_t left = count; left > 0;) {
        if (mBuffer.size() - mFill < kPlyVertexBytes) flushBuffer();
        const std::size_t records =
            std::min<std::uint64_t>(left, (mBuffer.size() - mFill) / kPlyVertexBytes);
        const std::size_t bytes = records * kPlyVertexBytes;
        if (std::fread(mBuffer.data() + mFill, 1, bytes, in) != bytes)
            throw FormatError("PLY file '" + ply.string() + "': ends before its " +
                              std::to_string(count) + " vertices");
        mFill += bytes;
        mCount += records;
        left -= records;
    }
    if (std::fgetc(in) != EOF)
        throw FormatError("PLY file '" + ply.string() + "': holds more than its " +
                          std::to_string(count) + " vertices");
}

void PlyPointWriter::flushBuffer() {
    if (mFill == 0) return;
    if (std::fwrite(mBuffer.data(), 1, mFill, mFile) != mFill) {
        const int err = errno;
        throw IoError("cannot write to PLY file '" + publicPath(mPath).string() + "': " + errnoText(err));
    }
    mFill = 0;
}

void PlyPointWriter::close() {
    if (!mFile) return;
    // Whatever happens below, the FILE is released exactly once.
    struct Closer {
        std::FILE*& file;
        ~Closer() {
            if (file) std::fclose(file);
            file = nullptr;
        }
    };
    Closer closer{mFile};
    finish();
    std::FILE* f = std::exchange(mFile, nullptr);
    if (std::fclose(f) != 0) {
        const int err = errno;
        throw IoError("cannot close PLY file '" + publicPath(mPath).string() + "': " + errnoText(err));
    }
}

void PlyPointWriter::finish() {
    flushBuffer();
    constexpr std::uint64_t kMaxCount = 9'999'999'999ULL;
    static_assert(kPlyCountDigits == 10, "kMaxCount must match the count width");
    if (mCount > kMaxCount)
        throw IoError("PLY file '" + publicPath(mPath).string() + "': " + std::to_string(mCount) +
                      " vertices do not fit the " + std::to_string(kPlyCountDigits) +
                      "-digit count field");
    std::string digits = std::to_string(mCount);
    digits.insert(0, static_cast<std::size_t>(kPlyCountDigits) - digits.size(), '0');
    // Seeking back over a file opened "wb" is fine: only the count digits are rewritten, and
    // the file length (already final) does not change.
    if (std::fseek(mFile, mCountOffset, SEEK_SET) != 0 ||
        std::fwrite(digits.data(), 1, digits.size(), mFile) != digits.size() ||
        std::fflush(mFile) != 0) {
        const int err = errno;
        throw IoError("cannot patch the vertex count in PLY file '" + publicPath(mPath).string() +
                      "': " + errnoText(err));
    }
}

// ------------------------------------------------------------------------------------------
// Reader

namespace {

enum class PlyType { Int8, UInt8, Int16, UInt16, Int32, UInt32, Float32, Float64 };

std::optional<PlyType> plyTypeFromName(const std::string& s) {
    if (s == "char" || s == "int8") return PlyType::Int8;
    if (s == "uchar" || s == "uint8") return PlyType::UInt8;
    if (s == "short" || s == "int16") return PlyType::Int16;
    if (s == "ushort" || s == "uint16") return PlyType::UInt16;
    if (s == "int" || s == "int32") return PlyType::Int32;
    if (s == "uint" || s == "uint32") return PlyType::UInt32;
    if (s == "float" || s == "float32") return PlyType::Float32;
    if (s == "double" || s == "float64") return PlyType::Float64;
    return std::nullopt;
}

std::size_t plyTypeSize(PlyType t) {
    switch (t) {
        case PlyType::Int8:
        case PlyType::UInt8: return 1;
        case PlyType::Int16:
        case PlyType::UInt16: return 2;
        case PlyType::Int32:
        case PlyType::UInt32:
        case PlyType::Float32: return 4;
        case PlyType::Float64: return 8;
    }
    return 0;
}

// Every integer and float of the supported types is exact in a double.
double decode(PlyType t, const unsigned char* p) {
    std::uint64_t u = 0;
    const std::size_t n = plyTypeSize(t);
    for (std::size_t b = 0; b < n; ++b) u |= std::uint64_t{p[b]} << (8 * b);
    switch (t) {
        case PlyType::Int8: return static_cast<std::int8_t>(static_cast<std::uint8_t>(u));
        case PlyType::UInt8: return static_cast<double>(u);
        case PlyType::Int16: return static_cast<std::int16_t>(static_cast<std::uint16_t>(u));
        case PlyType::UInt16: return static_cast<double>(u);
        case PlyType::Int32: return static_cast<std::int32_t>(static_cast<std::uint32_t>(u));
        case PlyType::UInt32: return static_cast<double>(u);
        case PlyType::Float32: {
            const auto bits = static_cast<std::uint32_t>(u);
            float f;
            std::memcpy(&f, &bits, sizeof f);
            return f;
        }
        case PlyType::Float64: {
            double d;
            std::memcpy(&d, &u, sizeof d);
            return d;
        }
    }
    return 0.0;
}

struct PlyProperty {
    std::string name;
    PlyType type = PlyType::UInt8;
    bool isList = false;
    PlyType countType = PlyType::UInt8;
};

struct PlyElement {
    std::string name;
    std::uint64_t count = 0;
    std::vector<PlyProperty> properties;

    bool fixedSize() const {
        return std::none_of(properties.begin(), properties.end(),
                            [](const PlyProperty& p) { return p.isList; });
    }
    std::size_t recordBytes() const {
        std::size_t n = 0;
        for (const PlyProperty& p : properties) n += plyTypeSize(p.type);
        return n;
    }
};

std::vector<std::string> words(const std::string& line) {
    std::istringstream in(line);
    std::vector<std::string> w;
    for (std::string s; in >> s;) w.push_back(s);
    return w;
}

class PlyReader {
public:
    explicit PlyReader(const fs::path& path) : mPath(path), mIn(path, std::ios::binary) {
        if (!mIn) {
            const int err = errno;
            throw IoError("cannot open PLY file '" + path.string() + "': " + errnoText(err));
        }
    }

    std::vector<IsoVertex> read() {
        const std::vector<PlyElement> elements = readHeader();
        std::vector<IsoVertex> vertices;
        bool sawVertex = false;
        for (const PlyElement& e : elements) {
            if (e.name == "vertex") {
                vertices = readVertices(e);
                sawVertex = true;
            } else {
                skipElement(e);
            }
        }
        if (!sawVertex) fail("has no element 'vertex'");
        mIn.peek();
        if (!mIn.eof()) {
            const std::streamoff here = mIn.tellg();
            mIn.seekg(0, std::ios::end);
            fail("has " + std::to_string(mIn.tellg() - here) +
                 " bytes after the last element (vertex count in the header too small?)");
        }
        return vertices;
    }

private:
    [[noreturn]] void fail(const std::string& what) const {
        throw FormatError("PLY file '" + publicPath(mPath).string() + "' " + what);
    }

    std::string headerLine() {
        std::string line;
        if (!std::getline(mIn, line)) fail("ends inside its header (no 'end_header')");
        if (!line.empty() && line.back() == '\r') line.pop_back();
        return line;
    }

    std::vector<PlyElement> readHeader() {
        if (headerLine() != "ply") fail("does not start with 'ply'");
        std::vector<PlyElement> elements;
        bool sawFormat = false;
        for (;;) {
            const std::string line = headerLine();
            const std::vector<std::string> w = words(line);
            if (w.empty()) continue;
            if (w[0] == "end_header") break;
            if (w[0] == "comment" || w[0] == "obj_info") continue;
            if (w[0] == "format") {
                if (w.size() != 3 || w[1] != "binary_little_endian" || w[2] != "1.0")
                    fail("has '" + line + "', expected 'format binary_little_endian 1.0'");
                sawFormat = true;
            } else if (w[0] == "element") {
                if (w.size() != 3) fail("has a malformed element line '" + line + "'");
                PlyElement e;
                e.name = w[1];
                try {
                    std::size_t used = 0;
                    e.count = std::stoull(w[2], &used, 10);
                    if (used != w[2].size() || w[2][0] == '-') throw std::invalid_argument("");
                } catch (const std::exception&) {
                    fail("has a malformed element count in '" + line + "'");
                }
                elements.push_back(std::move(e));
            } else if (w[0] == "property") {
                if (elements.empty()) fail("has a property before any element: '" + line + "'");
                PlyProperty p;
                std::optional<PlyType> t, c;
                if (w.size() == 3 && (t = plyTypeFromName(w[1]))) {
                    p.type = *t;
                    p.name = w[2];
                } else if (w.size() == 5 && w[1] == "list" && (c = plyTypeFromName(w[2])) &&
                           (t = plyTypeFromName(w[3]))) {
                    p.isList = true;
                    p.countType = *c;
                    p.type = *t;
                    p.name = w[4];
                } else {
                    fail("has a malformed property line '" + line + "'");
                }
                elements.back().properties.push_back(std::move(p));
            } else {
                fail("has an unknown header line '" + line + "'");
            }
        }
        if (!sawFormat) fail("has no 'format' line");
        return elements;
    }

    void readBytes(unsigned char* dst, std::size_t n, const PlyElement& e, std::uint64_t row) {
        mIn.read(reinterpret_cast<char*>(dst), static_cast<std::streamsize>(n));
        if (static_cast<std::size_t>(mIn.gcount()) != n)
            fail("is truncated: it ends in " + e.name + " " + std::to_string(row) + " of " +
                 std::to_string(e.count));
    }

    // Reads one record of e into values (one double per property; lists are skipped and
    // give 0), so fixed and variable-size records share the decoding below.
    void readRecord(const PlyElement& e, std::uint64_t row, std::vector<double>& values) {
        std::array<unsigned char, 8> scalar{};
        for (std::size_t i = 0; i < e.properties.size(); ++i) {
            const PlyProperty& p = e.properties[i];
            if (!p.isList) {
                readBytes(scalar.data(), plyTypeSize(p.type), e, row);
                values[i] = decode(p.type, scalar.data());
                continue;
            }
            readBytes(scalar.data(), plyTypeSize(p.countType), e, row);
            const double n = decode(p.countType, scalar.data());
            if (n < 0) fail("has a negative list length in " + e.name + " " + std::to_string(row));
            const auto bytes = static_cast<std::size_t>(n) * plyTypeSize(p.type);
            mIn.ignore(static_cast<std::streamsize>(bytes));
            if (static_cast<std::size_t>(mIn.gcount()) != bytes)
                fail("is truncated: it ends in " + e.name + " " + std::to_string(row) + " of " +
                     std::to_string(e.count));
            values[i] = 0.0;
        }
    }

    void skipElement(const PlyElement& e) {
        if (e.fixedSize()) {
            const std::uint64_t bytes = e.count * e.recordBytes();
            mIn.ignore(static_cast<std::streamsize>(bytes));
            if (static_cast<std::uint64_t>(mIn.gcount()) != bytes)
                fail("is truncated: it ends inside element '" + e.name + "'");
            return;
        }
        std::vector<double> values(e.properties.size());
        for (std::uint64_t r = 0; r < e.count; ++r) readRecord(e, r, values);
    }

    std::vector<IsoVertex> readVertices(const PlyElement& e) {
        static const std::array<const char*, 11> kNames = {
            "x", "y", "z", "type", "dx", "dy", "dz", "cube_i", "cube_j", "cube_k", "gradients"};
        std::array<std::size_t, kNames.size()> column{};
        for (std::size_t n = 0; n < kNames.size(); ++n) {
            const auto it = std::find_if(e.properties.begin(), e.properties.end(),
                                         [&](const PlyProperty& p) { return p.name == kNames[n]; });
            if (it == e.properties.end() || it->isList)
                fail(std::string("has no scalar vertex property '") + kNames[n] + "'");
            column[n] = static_cast<std::size_t>(it - e.properties.begin());
        }
        std::vector<IsoVertex> out;
        // The count comes from the file; cap the up-front reservation so a corrupt count
        // fails as "truncated" instead of as an allocation failure.
        out.reserve(static_cast<std::size_t>(std::min<std::uint64_t>(e.count, 1u << 20)));
        std::vector<double> values(e.properties.size());
        for (std::uint64_t r = 0; r < e.count; ++r) {
            readRecord(e, r, values);
            IsoVertex v;
            const auto at = [&](std::size_t n) { return values[column[n]]; };
            v.positionMm = {at(0), at(1), at(2)};
            const double type = at(3);
            if (type != 1.0 && type != 2.0 && type != 3.0) {
                std::ostringstream t;
                t << type;
                fail("has vertex " + std::to_string(r) + " of type " + t.str() +
                     ", expected 1 (smooth), 2 (edge) or 3 (corner)");
            }
            v.type = static_cast<VertexType>(static_cast<std::uint8_t>(type));
            v.direction = {static_cast<float>(at(4)), static_cast<float>(at(5)),
                           static_cast<float>(at(6))};
            v.cube = {static_cast<Index>(at(7)), static_cast<Index>(at(8)),
                      static_cast<Index>(at(9))};
            v.selectedCount = static_cast<std::uint8_t>(std::clamp(at(10), 0.0, 255.0));
            out.push_back(v);
        }
        return out;
    }

    fs::path mPath;
    std::ifstream mIn;
};

}  // namespace

std::vector<IsoVertex> readPly(const fs::path& path) { return PlyReader(path).read(); }

}  // namespace sharpct::io
