// Tests for io/nrrd.hpp: the shared sharpiso volumes, writer -> reader round trips for every
// sample type, hand-made big-endian / gzip / detached fixtures, and every rejected input with
// its exception type and message. Fixtures are written to a fresh temporary folder per test.
#include "sharpct/io/nrrd.hpp"

#include "sharpct/error.hpp"

#include "support/expect_throw.hpp"
#include "support/temp_dir.hpp"

#include "support/shared_data.hpp"
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <functional>
#include <limits>
#include <sstream>
#include <string>
#include <vector>

namespace fs = std::filesystem;
using namespace sharpct;
using namespace sharpct::io;

namespace {

const fs::path kTestData = SHARPCT_TESTDATA_DIR;


bool hostIsLittle() {
    const std::uint16_t one = 1;
    unsigned char b = 0;
    std::memcpy(&b, &one, 1);
    return b == 1;
}

// The bytes of `values` in the requested byte order, independent of the host's.
template <class T>
std::string bytesOf(const std::vector<T>& values, bool bigEndian = false) {
    std::string out(values.size() * sizeof(T), '\0');
    std::memcpy(out.data(), values.data(), out.size());
    if (bigEndian == hostIsLittle())
        for (std::size_t i = 0; i < values.size(); ++i)
            std::reverse(out.begin() + static_cast<std::ptrdiff_t>(i * sizeof(T)),
                         out.begin() + static_cast<std::ptrdiff_t>((i + 1) * sizeof(T)));
    return out;
}

// An attached header from field lines (magic and terminating blank line added).
std::string header(const std::vector<std::string>& lines, const std::string& magic = "NRRD0004") {
    std::string h = magic + "\n";
    for (const std::string& l : lines) h += l + "\n";
    return h + "\n";
}

std::vector<float> ramp(std::size_t n) {
    std::vector<float> v(n);
    for (std::size_t i = 0; i < n; ++i) v[i] = 0.5f * static_cast<float>(i) - 3.0f;
    return v;
}

std::string slurp(const fs::path& p) {
    std::ifstream in(p, std::ios::binary);
    std::ostringstream s;
    s << in.rdbuf();
    return s.str();
}

// The data section of an attached-header file (everything after the first blank line).
std::string dataSection(const std::string& file) {
    const std::size_t blank = file.find("\n\n");
    return file.substr(blank + 2);
}

class NrrdTest : public sharpct_test::TempDirTest {
protected:
    NrrdTest() : TempDirTest("sharpct-nrrd") {}

    fs::path path(const std::string& name) const { return mDir / name; }

    fs::path write(const std::string& name, const std::string& contents) const {
        const fs::path p = path(name);
        fs::create_directories(p.parent_path());
        std::ofstream out(p, std::ios::binary);
        out.write(contents.data(), static_cast<std::streamsize>(contents.size()));
        return p;
    }

    NrrdReadOptions capture() {
        NrrdReadOptions o;
        o.warn = [this](const std::string& m) { mWarnings.push_back(m); };
        return o;
    }

    bool warned(const std::string& part) const {
        return std::any_of(mWarnings.begin(), mWarnings.end(),
                           [&](const std::string& w) { return w.find(part) != std::string::npos; });
    }

    // A small valid float file; `fields` replace or extend the defaults.
    fs::path floatFile(const std::string& name, const std::vector<std::string>& fields,
                       const std::string& data) const {
        return write(name, header(fields) + data);
    }

    std::vector<std::string> mWarnings;
};

// A 2x3x4 float header without geometry, and the same with unit spacing.
const std::vector<std::string> kNoGeometry = {"type: float", "dimension: 3", "sizes: 2 3 4",
                                              "endian: little", "encoding: raw"};
const std::vector<std::string> kFloat234 = [] {
    std::vector<std::string> h = kNoGeometry;
    h.push_back("spacings: 1 1 1");
    return h;
}();

std::vector<std::string> with(std::vector<std::string> lines, const std::string& extra) {
    lines.push_back(extra);
    return lines;
}

std::vector<std::string> without(std::vector<std::string> lines, const std::string& prefix) {
    lines.erase(std::remove_if(lines.begin(), lines.end(),
                               [&](const std::string& l) { return l.rfind(prefix, 0) == 0; }),
                lines.end());
    return lines;
}

// ---------------------------------------------------------------------------------------------
// The shared sharpiso volumes

TEST_F(NrrdTest, ReadsSharedScalarVolume) {
    SHARPCT_REQUIRE_SHARED_DATA();
    const fs::path p = kTestData / "cube3D.A10x.nrrd";
    const Volume v = readNrrd(p, capture());
    EXPECT_TRUE(mWarnings.empty());
    EXPECT_EQ(v.dims(), (Index3{10, 10, 10}));
    EXPECT_EQ(v.scalarType(), ScalarType::Float32);
    EXPECT_EQ(v.components(), 1);
    EXPECT_EQ(v.byteCount(), 4000u);
    EXPECT_EQ(v.geometry().spacingMm, (Vec3d{1, 1, 1}));
    EXPECT_EQ(v.geometry().originMm, (Vec3d{0, 0, 0}));
    EXPECT_EQ(v.keyValues.at("center"), "4.8 4.7 4.6");
    EXPECT_EQ(v.keyValues.at("ijkDatasetType"), "cube");
    EXPECT_FALSE(v.isovalueHint);
    EXPECT_EQ(v.sourcePath, p.string());

    const NrrdHeader h = readNrrdHeader(p, capture());
    EXPECT_EQ(h.magic, "NRRD0002");
    EXPECT_FALSE(h.detached);
    EXPECT_EQ(h.dataPath, p);
    EXPECT_EQ(h.dataOffset, 230u);
    EXPECT_EQ(h.dataBytes(), 4000u);
    EXPECT_EQ(h.spacings, (std::vector<double>{1, 1, 1}));
    EXPECT_EQ(h.fields.at("type"), "float");
    ASSERT_TRUE(h.endian);
    EXPECT_EQ(*h.endian, NrrdEndian::Little);
}

TEST_F(NrrdTest, ReadsSharedGradientVolume) {
    SHARPCT_REQUIRE_SHARED_DATA();
    const Volume g = readNrrd(kTestData / "cube3D.A10x.grad.nrrd", capture());
    EXPECT_TRUE(mWarnings.empty());
    EXPECT_EQ(g.components(), 3);
    EXPECT_EQ(g.dims(), (Index3{10, 10, 10}));
    EXPECT_EQ(g.byteCount(), 12000u);
    EXPECT_EQ(g.geometry().spacingMm, (Vec3d{1, 1, 1}));
    EXPECT_EQ(g.keyValues.at("handleGradientDiscontinuity"), "setToZero");
    // The gradient of the scalar cube field is not zero everywhere (checks we read data).
    double maxNorm = 0;
    forEach(g.geometry().vertexBox(), [&](const Index3& p) {
        const double n = std::hypot(g.valueAt(p, 0), g.valueAt(p, 1), g.valueAt(p, 2));
        maxNorm = std::max(maxNorm, n);
    });
    EXPECT_GT(maxNorm, 0.5);
}

TEST_F(NrrdTest, MissingSpacingDefaultsToOneWithWarning) {
    SHARPCT_REQUIRE_SHARED_DATA();
    const fs::path p = kTestData / "cube3D.A10x.unoiseB.nrrd";
    const Volume v = readNrrd(p, capture());
    EXPECT_EQ(v.geometry().spacingMm, (Vec3d{1, 1, 1}));
    ASSERT_EQ(mWarnings.size(), 1u);
    EXPECT_EQ(mWarnings[0], p.string() + ": no spacing given, using 1");

    // Without a sink the warning goes to stderr.
    ::testing::internal::CaptureStderr();
    (void)readNrrd(p);
    const std::string err = ::testing::internal::GetCapturedStderr();
    EXPECT_EQ(err, "warning: " + p.string() + ": no spacing given, using 1\n");
}

TEST_F(NrrdTest, ReadsEverySharedFile) {
    SHARPCT_REQUIRE_SHARED_DATA();
    int count = 0;
    for (const auto& entry : fs::directory_iterator(kTestData)) {
        if (entry.path().extension() != ".nrrd") continue;
        SCOPED_TRACE(entry.path().string());
        const Volume v = readNrrd(entry.path(), capture());
        const bool grad = entry.path().string().find(".grad.") != std::string::npos;
        EXPECT_EQ(v.components(), grad ? 3 : 1);
        EXPECT_EQ(v.scalarType(), ScalarType::Float32);
        for (int d = 0; d < 3; ++d) EXPECT_EQ(v.geometry().spacingMm[d], 1.0);
        ++count;
    }
    EXPECT_GE(count, 30);
}

// ---------------------------------------------------------------------------------------------
// Writer -> reader round trips

// Fill with a pattern that includes the type's extremes, so byte order mistakes show up.
template <class T>
void fillPattern(Volume& v) {
    T* p = v.data<T>();
    const std::size_t n = v.byteCount() / sizeof(T);
    for (std::size_t i = 0; i < n; ++i) {
        if constexpr (std::is_floating_point_v<T>) {
            p[i] = static_cast<T>(std::sin(static_cast<double>(i)) * 1e3) + static_cast<T>(0.1);
        } else {
            p[i] = static_cast<T>(static_cast<std::int64_t>(i * 2654435761u) %
                                  std::numeric_limits<T>::max());
        }
    }
    p[0] = std::numeric_limits<T>::lowest();
    p[1] = std::numeric_limits<T>::max();
    if constexpr (std::is_floating_point_v<T>) {
        p[2] = std::numeric_limits<T>::denorm_min();
        p[3] = static_cast<T>(-0.0);
    }
}

const ScalarType kAllTypes[] = {ScalarType::UInt8,  ScalarType::Int8,   ScalarType::UInt16,
                                ScalarType::Int16,  ScalarType::UInt32, ScalarType::Int32,
                                ScalarType::Float32, ScalarType::Float64};

Volume patternVolume(ScalarType t, int components) {
    GridGeometry g;
    g.dims = {5, 4, 3};
    g.spacingMm = {0.5, 0.1, 2.75};
    g.originMm = {-1.0, 2.5, 1.0 / 3.0};
    Volume v(g, t, components);
    visitScalarType(t, [&](auto tag) {
        fillPattern<decltype(tag)>(v);
        return 0;
    });
    v.keyValues["center"] = "4.8 4.7 4.6";
    v.keyValues["note"] = "two\nlines and a back\\slash";
    v.isovalueHint = 0.1 + 0.2;
    return v;
}

void expectSameVolume(const Volume& a, const Volume& b) {
    EXPECT_EQ(a.dims(), b.dims());
    EXPECT_EQ(a.scalarType(), b.scalarType());
    EXPECT_EQ(a.components(), b.components());
    EXPECT_EQ(a.geometry().spacingMm, b.geometry().spacingMm);
    EXPECT_EQ(a.geometry().originMm, b.geometry().originMm);
    ASSERT_EQ(a.byteCount(), b.byteCount());
    EXPECT_EQ(std::memcmp(a.bytes(), b.bytes(), a.byteCount()), 0);
    EXPECT_EQ(a.isovalueHint, b.isovalueHint);
    for (const auto& [k, val] : a.keyValues) {
        if (k == "isovalue") continue;
        ASSERT_TRUE(b.keyValues.count(k)) << k;
        EXPECT_EQ(b.keyValues.at(k), val);
    }
}

TEST_F(NrrdTest, RoundTripsEveryTypeRawAndGzip) {
    for (ScalarType t : kAllTypes) {
        for (int components : {1, 3}) {
            for (NrrdEncoding enc : {NrrdEncoding::Raw, NrrdEncoding::Gzip}) {
                SCOPED_TRACE(std::string(scalarTypeName(t)) + " components " +
                             std::to_string(components) +
                             (enc == NrrdEncoding::Gzip ? " gzip" : " raw"));
                const Volume v = patternVolume(t, components);
                const fs::path p = path(std::string("rt-") + scalarTypeName(t) + ".nrrd");
                NrrdWriteOptions wo;
                wo.encoding = enc;
                writeNrrd(p, v, wo);
                mWarnings.clear();
                const Volume r = readNrrd(p, capture());
                EXPECT_TRUE(mWarnings.empty()) << mWarnings.front();
                expectSameVolume(v, r);
                EXPECT_EQ(r.keyValues.at("isovalue"), "0.30000000000000004");
                const NrrdHeader h = readNrrdHeader(p, capture());
                EXPECT_EQ(h.magic, "NRRD0004");
                EXPECT_EQ(h.dimension, components == 1 ? 3 : 4);
                EXPECT_EQ(h.spaceDimension, 3);
                EXPECT_EQ(h.encoding, enc);
                EXPECT_EQ(h.kinds.size(), static_cast<std::size_t>(h.dimension));
            }
        }
    }
}

TEST_F(NrrdTest, WriterHeaderIsReadableText) {
    Volume v = patternVolume(ScalarType::Float32, 3);
    const fs::path p = path("grad.nrrd");
    writeNrrd(p, v);
    const std::string text = slurp(p);
    const std::string head = text.substr(0, text.find("\n\n") + 1);
    EXPECT_EQ(head.rfind("NRRD0004\n", 0), 0u);
    EXPECT_NE(head.find("type: float\n"), std::string::npos);
    EXPECT_NE(head.find("dimension: 4\n"), std::string::npos);
    EXPECT_NE(head.find("sizes: 3 5 4 3\n"), std::string::npos);
    EXPECT_NE(head.find("space directions: none (0.5,0,0) (0,0.10000000000000001,0) (0,0,2.75)\n"),
              std::string::npos);
    EXPECT_NE(head.find("kinds: vector domain domain domain\n"), std::string::npos);
    EXPECT_NE(head.find("space origin: (-1,2.5,0.33333333333333331)\n"), std::string::npos);
    EXPECT_NE(head.find("isovalue:=0.30000000000000004\n"), std::string::npos);
    EXPECT_NE(head.find("note:=two\\nlines and a back\\\\slash\n"), std::string::npos);
    EXPECT_EQ(text.size(), head.size() + 1 + v.byteCount());
}

TEST_F(NrrdTest, IsovalueHintReplacesIsovalueKey) {
    Volume v = patternVolume(ScalarType::UInt8, 1);
    v.keyValues["isovalue"] = "7";
    v.isovalueHint = 12.5;
    const fs::path p = path("iso.nrrd");
    writeNrrd(p, v);
    const Volume r = readNrrd(p, capture());
    ASSERT_TRUE(r.isovalueHint);
    EXPECT_EQ(*r.isovalueHint, 12.5);
    const std::string text = slurp(p);
    EXPECT_EQ(text.find("isovalue:=7"), std::string::npos);
}

TEST_F(NrrdTest, WriterRejectsUnwritableVolumes) {
    const fs::path p = path("bad.nrrd");
    EXPECT_THROW_WITH(writeNrrd(p, Volume()), ValueError, p.string(), "empty");
    {
        GridGeometry g;
        g.dims = {2, 2, 2};
        EXPECT_THROW_WITH(writeNrrd(p, Volume(g, ScalarType::Float32, 2)), ValueError,
                          "expected 1 or 3 components", "found 2");
        Volume v(g, ScalarType::Float32);
        v.geometry().spacingMm[1] = 0.0;
        EXPECT_THROW_WITH(writeNrrd(p, v), ValueError, "spacing must be positive", "axis 1");
    }
    Volume v = patternVolume(ScalarType::Int16, 1);
    v.keyValues["a:=b"] = "c";
    EXPECT_THROW_WITH(writeNrrd(p, v), ValueError, "a:=b", "':='");
    v.keyValues.clear();
    NrrdWriteOptions wo;
    wo.gzipLevel = 11;
    EXPECT_THROW_WITH(writeNrrd(p, v, wo), ValueError, "gzip level", "11");
    const fs::path noDir = path("missing-dir/out.nrrd");
    EXPECT_THROW_WITH(writeNrrd(noDir, v), IoError, noDir.string(), "cannot create");
}

// ---------------------------------------------------------------------------------------------
// Byte order, sample types

NrrdReadOptions quiet() {
    NrrdReadOptions o;
    o.warn = [](const std::string&) {};
    return o;
}

// Read p and compare its samples with `values` (in host order).
template <class T>
void checkSamples(const fs::path& p, const std::vector<T>& values) {
    const Volume v = readNrrd(p, quiet());
    ASSERT_EQ(v.scalarType(), scalarTypeOf<T>());
    ASSERT_EQ(v.byteCount(), values.size() * sizeof(T));
    const T* d = v.data<T>();
    for (std::size_t i = 0; i < values.size(); ++i) EXPECT_EQ(d[i], values[i]) << "sample " << i;
}

TEST_F(NrrdTest, ReadsBigAndLittleEndianByHand) {
    const std::vector<std::uint16_t> u16 = {0x0102, 0xfffe, 0, 1, 2, 3, 4, 0x8000};
    const std::vector<std::int16_t> i16 = {-2, 32767, -32768, 1, 0, -1, 258, -258};
    const std::vector<std::uint32_t> u32 = {0x01020304u, 0xffffffffu, 0, 1, 2, 3, 4, 5};
    const std::vector<std::int32_t> i32 = {-2, 2147483647, -2147483647 - 1, 1, 0, -1, 7, 8};
    const std::vector<float> f32 = {1.5f, -2.25f, 1e-30f, 3.4e38f, 0.f, 7.f, 8.f, 9.f};
    const std::vector<double> f64 = {1.5, -2.25, 1e-300, 1.7e308, 0., 7., 8., 1.0 / 3.0};
    for (const char* endian : {"big", "little"}) {
        const bool big = std::string(endian) == "big";
        SCOPED_TRACE(endian);
        auto make = [&](const std::string& type, const std::string& data) {
            return write(type + "-" + endian + ".nrrd",
                         header({"type: " + type, "dimension: 3", "sizes: 2 2 2",
                                 std::string("endian: ") + endian, "encoding: raw"}) +
                             data);
        };
        checkSamples(make("ushort", bytesOf(u16, big)), u16);
        checkSamples(make("short", bytesOf(i16, big)), i16);
        checkSamples(make("uint", bytesOf(u32, big)), u32);
        checkSamples(make("int", bytesOf(i32, big)), i32);
        checkSamples(make("float", bytesOf(f32, big)), f32);
        checkSamples(make("double", bytesOf(f64, big)), f64);
    }
    // A gzip big-endian file: the swap happens after inflating.
    {
        Volume le = patternVolume(ScalarType::Float64, 1);
        const fs::path gzLittle = path("le.nrrd");
        NrrdWriteOptions wo;
        wo.encoding = NrrdEncoding::Gzip;
        writeNrrd(gzLittle, le, wo);
        // Swap the raw data by hand, gzip it with our own writer as bytes of a uint8 volume.
        std::vector<double> vals(le.data<double>(), le.data<double>() + le.byteCount() / 8);
        const std::string beBytes = bytesOf(vals, true);
        GridGeometry g;
        g.dims = {static_cast<Index>(beBytes.size()), 1, 1};
        Volume carrier(g, ScalarType::UInt8);
        std::memcpy(carrier.bytes(), beBytes.data(), beBytes.size());
        const fs::path tmp = path("carrier.nrrd");
        writeNrrd(tmp, carrier, wo);
        const fs::path be = write("be-gzip.nrrd",
                                  header({"type: double", "dimension: 3", "sizes: 5 4 3",
                                          "endian: big", "encoding: gzip"}) +
                                      dataSection(slurp(tmp)));
        const Volume r = readNrrd(be, capture());
        ASSERT_EQ(r.byteCount(), le.byteCount());
        EXPECT_EQ(std::memcmp(r.bytes(), le.bytes(), le.byteCount()), 0);
    }
}

TEST_F(NrrdTest, OneByteTypesNeedNoEndian) {
    const std::vector<std::int8_t> vals = {-128, 127, 0, 1, -1, 2, -2, 3};
    const fs::path p = write("i8.nrrd", header({"type: signed char", "dimension: 3",
                                                "sizes: 2 2 2", "encoding: raw"}) +
                                            bytesOf(vals));
    checkSamples(p, vals);
}

TEST_F(NrrdTest, AcceptsEveryNrrdTypeName) {
    const std::vector<std::pair<std::string, ScalarType>> names = {
        {"signed char", ScalarType::Int8},      {"int8", ScalarType::Int8},
        {"int8_t", ScalarType::Int8},           {"uchar", ScalarType::UInt8},
        {"unsigned char", ScalarType::UInt8},   {"uint8", ScalarType::UInt8},
        {"uint8_t", ScalarType::UInt8},         {"short", ScalarType::Int16},
        {"short int", ScalarType::Int16},       {"signed short", ScalarType::Int16},
        {"signed short int", ScalarType::Int16}, {"int16", ScalarType::Int16},
        {"int16_t", ScalarType::Int16},         {"ushort", ScalarType::UInt16},
        {"unsigned short", ScalarType::UInt16}, {"unsigned short int", ScalarType::UInt16},
        {"uint16", ScalarType::UInt16},         {"uint16_t", ScalarType::UInt16},
        {"int", ScalarType::Int32},             {"signed int", ScalarType::Int32},
        {"int32", ScalarType::Int32},           {"int32_t", ScalarType::Int32},
        {"uint", ScalarType::UInt32},           {"unsigned int", ScalarType::UInt32},
        {"uint32", ScalarType::UInt32},         {"uint32_t", ScalarType::UInt32},
        {"float", ScalarType::Float32},         {"double", ScalarType::Float64},
        {"UNSIGNED   Short", ScalarType::UInt16}};
    for (const auto& [name, type] : names) {
        SCOPED_TRACE(name);
        const std::string data(8 * scalarSize(type), '\0');
        const fs::path p = write("t.nrrd", header({"type: " + name, "dimension: 3",
                                                   "sizes: 2 2 2", "endian: little",
                                                   "encoding: raw"}) +
                                               data);
        const Volume v = readNrrd(p, capture());
        EXPECT_EQ(v.scalarType(), type);
        EXPECT_EQ(readNrrdHeader(p, capture()).typeName, name);
    }
}

TEST_F(NrrdTest, RejectsUnsupportedTypes) {
    for (const std::string name : {"int64", "uint64", "long long", "unsigned long long int",
                                   "longlong", "ulonglong", "int64_t", "uint64_t", "block"}) {
        SCOPED_TRACE(name);
        const fs::path p = write("t.nrrd", header({"type: " + name, "dimension: 3",
                                                   "sizes: 2 2 2", "endian: little",
                                                   "encoding: raw"}) +
                                               std::string(64, '\0'));
        EXPECT_THROW_WITH(readNrrd(p), FormatError, p.string(), "unsupported type", name);
    }
    const fs::path p = write("t.nrrd", header({"type: quaternion", "dimension: 3",
                                               "sizes: 2 2 2", "encoding: raw"}));
    EXPECT_THROW_WITH(readNrrd(p), FormatError, p.string(), "unknown type 'quaternion'");
}

// ---------------------------------------------------------------------------------------------
// gzip

// A gzip stream (as NRRD embeds it) that inflates to `bytes`, made with the writer.
std::string gzipOf(const fs::path& scratch, const std::string& bytes) {
    GridGeometry g;
    g.dims = {static_cast<Index>(bytes.size()), 1, 1};
    Volume carrier(g, ScalarType::UInt8);
    std::memcpy(carrier.bytes(), bytes.data(), bytes.size());
    NrrdWriteOptions wo;
    wo.encoding = NrrdEncoding::Gzip;
    writeNrrd(scratch, carrier, wo);
    return dataSection(slurp(scratch));
}

TEST_F(NrrdTest, GzipWithByteSkipAndSeveralMembers) {
    const std::vector<float> vals = ramp(24);
    const std::string data = bytesOf(vals);
    // Byte skip counts decompressed bytes for gzip.
    const std::string skipped = gzipOf(path("s.nrrd"), std::string(10, 'x') + data);
    const fs::path p1 = floatFile(
        "skip.nrrd", with(with(without(kFloat234, "encoding"), "encoding: gz"), "byte skip: 10"),
        skipped);
    checkSamples(p1, vals);

    // Two concatenated gzip members make one stream (what `cat a.gz b.gz` produces).
    const std::string twoMembers = gzipOf(path("a.nrrd"), data.substr(0, 40)) +
                                   gzipOf(path("b.nrrd"), data.substr(40));
    const fs::path p2 =
        floatFile("members.nrrd", with(without(kFloat234, "encoding"), "encoding: gzip"),
                  twoMembers);
    checkSamples(p2, vals);
}

TEST_F(NrrdTest, GzipIgnoresTrailingBytes) {
    const std::vector<float> vals = ramp(24);
    const std::string gz = gzipOf(path("g.nrrd"), bytesOf(vals));
    const fs::path p = floatFile("trailing.nrrd",
                                 with(without(kFloat234, "encoding"), "encoding: gzip"),
                                 gz + "\n");
    checkSamples(p, vals);
}

TEST_F(NrrdTest, RejectsBrokenGzip) {
    const std::string data = bytesOf(ramp(24));
    const std::string gz = gzipOf(path("g.nrrd"), data);
    const auto gzHeader = with(without(kFloat234, "encoding"), "encoding: gzip");

    // Cut in the middle: the stream ends before the data are complete.
    const fs::path cut = floatFile("cut.nrrd", gzHeader, gz.substr(0, gz.size() / 2));
    EXPECT_THROW_WITH(readNrrd(cut), FormatError, cut.string(), "gzip stream ends early",
                      "header says 96 bytes");
    // Only the trailer missing: the data are complete but unverified.
    const fs::path noTrailer = floatFile("notrailer.nrrd", gzHeader, gz.substr(0, gz.size() - 8));
    EXPECT_THROW_WITH(readNrrd(noTrailer), FormatError, noTrailer.string(),
                      "gzip stream ends early");
    // Wrong CRC-32 in the trailer.
    std::string badCrc = gz;
    badCrc[badCrc.size() - 8] = static_cast<char>(badCrc[badCrc.size() - 8] ^ 0x5a);
    const fs::path crc = floatFile("crc.nrrd", gzHeader, badCrc);
    EXPECT_THROW_WITH(readNrrd(crc), FormatError, crc.string(), "corrupt gzip data",
                      "incorrect data check");
    // Not gzip at all.
    const fs::path notGz = floatFile("notgz.nrrd", gzHeader, data);
    EXPECT_THROW_WITH(readNrrd(notGz), FormatError, notGz.string(), "corrupt gzip data");
    // The header announces less data than the stream holds.
    const fs::path lies = floatFile(
        "lies.nrrd", with(without(gzHeader, "sizes"), "sizes: 2 3 3"), gz);
    EXPECT_THROW_WITH(readNrrd(lies), FormatError, lies.string(), "header says 72 bytes",
                      "gzip stream holds 96 bytes");
    // ... or more.
    const fs::path more = floatFile(
        "more.nrrd", with(without(gzHeader, "sizes"), "sizes: 2 3 5"), gz);
    EXPECT_THROW_WITH(readNrrd(more), FormatError, more.string(), "gzip stream ends early",
                      "header says 120 bytes", "stream holds 96 bytes");
}

TEST_F(NrrdTest, AGzipStreamTooShortForItsSizesIsRefusedBeforeInflating) {
    // Deflate expands at most 1032:1. A 4 KB stream of zeros "holding 5000^3 floats" (500 GB)
    // is refused at open, without allocating or inflating anything.
    const std::string zeros(4096, '\0');
    const std::string gz = gzipOf(path("z.nrrd"), zeros);
    const auto gzHeader = with(without(kFloat234, "encoding"), "encoding: gzip");
    const fs::path big = floatFile("big.nrrd", with(without(gzHeader, "sizes"), "sizes: 5000 5000 5000"), gz);
    EXPECT_THROW_WITH(readNrrd(big), FormatError, big.string(),
                      "header says 500000000000 bytes", "holds at most");
    // A real stream near the bound: 4 MiB of zeros at ~1000:1 opens and reads.
    const std::string many(std::size_t{4} << 20, '\0');
    const std::string gzMany = gzipOf(path("m.nrrd"), many);
    EXPECT_LT(gzMany.size(), std::size_t{8192});
    const fs::path ok = floatFile("ok.nrrd", with(without(gzHeader, "sizes"), "sizes: 1024 1024 1"), gzMany);
    const Volume v = readNrrd(ok);
    EXPECT_EQ(v.geometry().dims, (Index3{1024, 1024, 1}));
}

// ---------------------------------------------------------------------------------------------
// Detached headers, skips

TEST_F(NrrdTest, DetachedHeaderWithLineAndByteSkip) {
    const std::vector<float> vals = ramp(24);
    write("sub/vol.raw", "first text line\nsecond\nJUNK!" + bytesOf(vals));
    const fs::path nhdr = write(
        "vol.nhdr", header(with(with(with(kFloat234, "data file: ./sub/vol.raw"), "line skip: 2"),
                                "byte skip: 5")));
    checkSamples(nhdr, vals);
    const NrrdHeader h = readNrrdHeader(nhdr, capture());
    EXPECT_TRUE(h.detached);
    EXPECT_EQ(h.dataPath, (mDir / "sub/vol.raw").lexically_normal());
    EXPECT_EQ(h.lineSkip, 2);
    EXPECT_EQ(h.byteSkip, 5);
    EXPECT_EQ(h.dataOffset, 0u);

    // "datafile:" spelling, an absolute path, and a header that ends at end of file.
    const std::string abs = (mDir / "sub/vol.raw").string();
    std::string text = "NRRD0005\n";
    for (const std::string& l : kFloat234) text += l + "\n";
    text += "datafile: " + abs + "\nlineskip: 2\nbyteskip: 5\n";
    checkSamples(write("abs.nhdr", text), vals);

    // gzip data in the detached file.
    const std::string gz = gzipOf(path("g.nrrd"), bytesOf(vals));
    write("vol.raw.gz", gz);
    const fs::path gzh = write("gz.nhdr", header(with(with(without(kFloat234, "encoding"),
                                                               "encoding: gzip"),
                                                          "data file: vol.raw.gz")));
    checkSamples(gzh, vals);
}

TEST_F(NrrdTest, ByteSkipMinusOneReadsTheEndOfTheFile) {
    const std::vector<float> vals = ramp(24);
    write("tail.raw", std::string(100, '#') + bytesOf(vals));
    checkSamples(
        write("tail.nhdr", header(with(with(kFloat234, "data file: tail.raw"), "byte skip: -1"))),
        vals);
    // Attached, with junk between the header and the data.
    checkSamples(
        floatFile("tail.nrrd", with(kFloat234, "byte skip: -1"), "junk junk" + bytesOf(vals)),
        vals);
    const fs::path shortFile = floatFile("short.nrrd", with(kFloat234, "byte skip: -1"),
                                         bytesOf(vals).substr(4));
    EXPECT_THROW_WITH(readNrrd(shortFile), FormatError, shortFile.string(), "truncated data",
                      "header says 96 bytes", "file has 92 bytes");
    const fs::path gz = floatFile(
        "gz.nrrd", with(with(without(kFloat234, "encoding"), "encoding: gzip"), "byte skip: -1"),
        "");
    EXPECT_THROW_WITH(readNrrd(gz), FormatError, gz.string(), "byte skip -1",
                      "only allowed with raw");
}

TEST_F(NrrdTest, RejectsBadDetachedHeaders) {
    const fs::path missing =
        write("missing.nhdr", header(with(kFloat234, "data file: nowhere.raw")));
    EXPECT_THROW_WITH(readNrrd(missing), IoError, (mDir / "nowhere.raw").string(),
                      "no such file");
    const fs::path list = write("list.nhdr", header(with(kFloat234, "data file: LIST")) +
                                                 "a.raw\nb.raw\n");
    EXPECT_THROW_WITH(readNrrd(list), FormatError, list.string(), "multi-file data", "LIST");
    const fs::path pattern =
        write("pattern.nhdr", header(with(kFloat234, "data file: slice%03d.raw 1 4 1")));
    EXPECT_THROW_WITH(readNrrd(pattern), FormatError, pattern.string(), "multi-file data");
    write("few.raw", "one line\n");
    const fs::path lines = write(
        "lines.nhdr", header(with(with(kFloat234, "data file: few.raw"), "line skip: 3")));
    EXPECT_THROW_WITH(readNrrd(lines), FormatError, (mDir / "few.raw").string(), "line skip 3",
                      "after 1 lines");
    const fs::path negSkip = floatFile("neg.nrrd", with(kFloat234, "byte skip: -2"), "");
    EXPECT_THROW_WITH(readNrrd(negSkip), FormatError, negSkip.string(), "byte skip", "'-2'");
}

// ---------------------------------------------------------------------------------------------
// Geometry

TEST_F(NrrdTest, SpaceDirectionsAndOrigin) {
    const std::string data = bytesOf(ramp(24));
    const fs::path p = floatFile(
        "space.nrrd",
        with(with(with(kNoGeometry, "space: left-posterior-superior"),
                  "space directions: (0.5,0,0) (0, 0.25, 0) (0,0,2)"),
             "space origin: (1,-2.5,3e1)"),
        data);
    const Volume v = readNrrd(p, capture());
    EXPECT_TRUE(mWarnings.empty());
    EXPECT_EQ(v.geometry().spacingMm, (Vec3d{0.5, 0.25, 2}));
    EXPECT_EQ(v.geometry().originMm, (Vec3d{1, -2.5, 30}));
    const NrrdHeader h = readNrrdHeader(p, capture());
    EXPECT_EQ(h.spaceDimension, 3);
    ASSERT_EQ(h.spaceDirections.size(), 3u);
    EXPECT_EQ(h.spaceDirections[1], (std::vector<double>{0, 0.25, 0}));

    EXPECT_TRUE(v.geometry().axisAligned());

    // Rotated axes (45 degrees about z, printed to 6 digits): the lengths become the
    // spacing, the unit vectors the directions.
    mWarnings.clear();
    const double c = std::sqrt(0.5);
    const fs::path rot = floatFile(
        "rot.nrrd",
        with(with(kNoGeometry, "space dimension: 3"),
             "space directions: (" + std::to_string(c) + "," + std::to_string(c) + ",0) (-" +
                 std::to_string(c) + "," + std::to_string(c) + ",0) (0,0,3)"),
        data);
    const Volume r = readNrrd(rot, capture());
    EXPECT_NEAR(r.geometry().spacingMm[0], 1.0, 1e-5);
    EXPECT_NEAR(r.geometry().spacingMm[1], 1.0, 1e-5);
    EXPECT_EQ(r.geometry().spacingMm[2], 3.0);
    EXPECT_TRUE(mWarnings.empty()) << mWarnings.front();
    const auto& d = r.geometry().directions;
    EXPECT_NEAR(d[0][0], c, 1e-12);
    EXPECT_NEAR(d[0][1], c, 1e-12);
    EXPECT_NEAR(d[1][0], -c, 1e-12);
    EXPECT_NEAR(d[1][1], c, 1e-12);
    EXPECT_EQ(d[2], (Vec3d{0, 0, 1}));
    // Voxel (1, 0, 2) lies at D (1, 0, 6).
    const Vec3d w = r.geometry().worldFromGrid({1, 0, 2});
    EXPECT_NEAR(w[0], c, 1e-6);
    EXPECT_NEAR(w[1], c, 1e-6);
    EXPECT_NEAR(w[2], 6.0, 1e-12);

    // A vector volume: the vector axis is "none", kinds say vector.
    mWarnings.clear();
    const fs::path vec = floatFile(
        "vec.nrrd",
        {"type: float", "dimension: 4", "sizes: 3 2 3 4", "endian: little", "encoding: raw",
         "space dimension: 3", "space directions: none (2,0,0) (0,3,0) (0,0,4)",
         "kinds: vector domain domain domain", "space origin: (0,0,0)"},
        bytesOf(ramp(72)));
    const Volume g = readNrrd(vec, capture());
    EXPECT_TRUE(mWarnings.empty());
    EXPECT_EQ(g.components(), 3);
    EXPECT_EQ(g.dims(), (Index3{2, 3, 4}));
    EXPECT_EQ(g.geometry().spacingMm, (Vec3d{2, 3, 4}));
}

TEST_F(NrrdTest, SpaceUnitsAreConvertedToMillimetres) {
    const std::string data = bytesOf(ramp(24));
    // 500 um voxels, a flip of y, the origin in um.
    const fs::path um = floatFile(
        "um.nrrd",
        with(with(with(with(kNoGeometry, "space: scanner-xyz"),
                       "space directions: (500,0,0) (0,-500,0) (0,0,250)"),
                  "space units: \"um\" \"\xc2\xb5m\" \"micron\""),
             "space origin: (1000,-2500,30000)"),
        data);
    const Volume v = readNrrd(um, capture());
    EXPECT_TRUE(mWarnings.empty());
    EXPECT_EQ(v.geometry().spacingMm, (Vec3d{0.5, 0.5, 0.25}));
    EXPECT_EQ(v.geometry().originMm, (Vec3d{1, -2.5, 30}));
    EXPECT_EQ(v.geometry().directions[1], (Vec3d{0, -1, 0}));
    const Vec3d w = v.geometry().worldFromGrid({1, 2, 3});
    EXPECT_EQ(w, (Vec3d{1.5, -3.5, 30.75}));

    // Metres and centimetres; `units:` scales `spacings:` and `axis mins:`.
    const fs::path m = floatFile(
        "m.nrrd",
        with(with(with(kNoGeometry, "space dimension: 3"),
                  "space directions: (0.001,0,0) (0,0.01,0) (0,0,0.002)"),
             "space units: m cm m"),
        data);
    const Volume mv = readNrrd(m, capture());
    EXPECT_NEAR(mv.geometry().spacingMm[0], 1.0, 1e-12);
    EXPECT_NEAR(mv.geometry().spacingMm[1], 0.1, 1e-12);
    EXPECT_NEAR(mv.geometry().spacingMm[2], 2.0, 1e-12);
    const fs::path axes = floatFile(
        "axes.nrrd",
        with(with(with(kNoGeometry, "spacings: 20 20 40"), "units: \"um\" \"um\" \"um\""),
             "axis mins: 100 200 300"),
        data);
    const Volume av = readNrrd(axes, capture());
    EXPECT_NEAR(av.geometry().spacingMm[0], 0.02, 1e-15);
    EXPECT_NEAR(av.geometry().spacingMm[2], 0.04, 1e-15);
    EXPECT_NEAR(av.geometry().originMm[1], 0.2, 1e-15);

    // An unknown unit is an error naming it; an empty one is mm with a warning.
    const fs::path bad = floatFile(
        "furlong.nrrd",
        with(with(with(kNoGeometry, "space dimension: 3"),
                  "space directions: (1,0,0) (0,1,0) (0,0,1)"),
             "space units: \"mm\" \"furlong\" \"mm\""),
        data);
    EXPECT_THROW_WITH(readNrrd(bad), FormatError, bad.string(), "space units", "'furlong'");
    const fs::path count = floatFile(
        "count.nrrd",
        with(with(with(kNoGeometry, "space dimension: 3"),
                  "space directions: (1,0,0) (0,1,0) (0,0,1)"),
             "space units: \"mm\" \"mm\""),
        data);
    EXPECT_THROW_WITH(readNrrd(count), FormatError, count.string(), "expected 3 units");
    mWarnings.clear();
    const fs::path empty = floatFile(
        "empty.nrrd",
        with(with(with(kNoGeometry, "space dimension: 3"),
                  "space directions: (2,0,0) (0,1,0) (0,0,1)"),
             "space units: \"\" \"mm\" \"mm\""),
        data);
    EXPECT_EQ(readNrrd(empty, capture()).geometry().spacingMm, (Vec3d{2, 1, 1}));
    EXPECT_TRUE(warned("space units of axis 0 is not given; assuming mm"));
}

TEST_F(NrrdTest, ShearedOrDegenerateDirectionsAreErrors) {
    const std::string data = bytesOf(ramp(24));
    for (const char* dirs : {"(1,0,0) (0.5,1,0) (0,0,1)", "(1,0,0) (2,0,0) (0,0,1)",
                             "(1,1,0) (1,1,0) (0,0,1)"}) {
        SCOPED_TRACE(dirs);
        const fs::path p = floatFile(
            "shear.nrrd",
            with(with(kNoGeometry, "space dimension: 3"), std::string("space directions: ") + dirs),
            data);
        EXPECT_THROW_WITH(readNrrd(p), FormatError, p.string(), "space directions",
                          "not at right angles");
    }
}

TEST_F(NrrdTest, WrittenDirectionsReadBack) {
    Volume v(GridGeometry{{2, 3, 4}, {0.5, 0.25, 2.0}, {1, 2, 3}}, ScalarType::Float32);
    const double c = 0.6, s = 0.8;  // a rotation about x, then a flip of x
    v.geometry().directions = {{{-1, 0, 0}, {0, c, s}, {0, -s, c}}};
    const fs::path p = mDir / "dirs.nrrd";
    writeNrrd(p, v);
    const Volume r = readNrrd(p, capture());
    EXPECT_TRUE(mWarnings.empty());
    for (int d = 0; d < 3; ++d) {
        EXPECT_NEAR(r.geometry().spacingMm[d], v.geometry().spacingMm[d], 1e-15);
        for (int k = 0; k < 3; ++k)
            EXPECT_NEAR(r.geometry().directions[d][k], v.geometry().directions[d][k], 1e-15);
    }
    EXPECT_EQ(r.geometry().originMm, v.geometry().originMm);
}

TEST_F(NrrdTest, SpacingEdgeCases) {
    const std::string data = bytesOf(ramp(24));
    // NaN on a spatial axis: 1 with a warning naming the axis.
    const fs::path nanSp = floatFile("nan.nrrd", with(kNoGeometry, "spacings: 2 nan 3"), data);
    const Volume v = readNrrd(nanSp, capture());
    EXPECT_EQ(v.geometry().spacingMm, (Vec3d{2, 1, 3}));
    EXPECT_TRUE(warned(nanSp.string() + ": spacing of axis 1 is nan, using 1"));

    // NaN on the vector axis of a 4-D file is normal and silent.
    mWarnings.clear();
    const fs::path vec = floatFile("vec.nrrd",
                                   {"type: float", "dimension: 4", "sizes: 3 2 3 4",
                                    "spacings: nan 0.5 0.75 1.25", "endian: little",
                                    "encoding: raw"},
                                   bytesOf(ramp(72)));
    const Volume g = readNrrd(vec, capture());
    EXPECT_TRUE(mWarnings.empty());
    EXPECT_EQ(g.geometry().spacingMm, (Vec3d{0.5, 0.75, 1.25}));

    // Zero, negative and infinite spacing are errors that say which axis.
    for (const std::string bad : {"0", "-1", "inf"}) {
        const fs::path p = floatFile("bad.nrrd", with(kNoGeometry, "spacings: 1 1 " + bad), data);
        EXPECT_THROW_WITH(readNrrd(p), FormatError, p.string(), "spacing of axis 2",
                          "must be positive");
    }
    // "none" as a spatial direction: 1 with a warning.
    mWarnings.clear();
    const fs::path none = floatFile(
        "none.nrrd", with(kNoGeometry, "space directions: (1,0,0) none (0,0,1)"), data);
    EXPECT_EQ(readNrrd(none, capture()).geometry().spacingMm, (Vec3d{1, 1, 1}));
    EXPECT_TRUE(warned("space direction of axis 1 is 'none'"));
    // A zero-length direction is an error.
    const fs::path zero = floatFile(
        "zero.nrrd", with(kNoGeometry, "space directions: (1,0,0) (0,0,0) (0,0,1)"), data);
    EXPECT_THROW_WITH(readNrrd(zero), FormatError, zero.string(), "axis 1", "zero length");
    // Both spacings and space directions.
    const fs::path both = floatFile(
        "both.nrrd",
        with(with(kNoGeometry, "spacings: 1 1 1"), "space directions: (1,0,0) (0,1,0) (0,0,1)"),
        data);
    EXPECT_THROW_WITH(readNrrd(both), FormatError, both.string(), "'spacings'",
                      "'space directions'", "only one");
    // Wrong number of entries.
    const fs::path count = floatFile("count.nrrd", with(kNoGeometry, "spacings: 1 1"), data);
    EXPECT_THROW_WITH(readNrrd(count), FormatError, count.string(), "expected 3 spacings",
                      "found 2");
    const fs::path dirs = floatFile(
        "dirs.nrrd", with(kNoGeometry, "space directions: (1,0,0) (0,1,0)"), data);
    EXPECT_THROW_WITH(readNrrd(dirs), FormatError, dirs.string(), "expected 3 entries");
    const fs::path comps = floatFile(
        "comps.nrrd", with(kNoGeometry, "space directions: (1,0,0) (0,1) (0,0,1)"), data);
    EXPECT_THROW_WITH(readNrrd(comps), FormatError, comps.string(), "vectors of 3 components");
    const fs::path word = floatFile("word.nrrd", with(kNoGeometry, "spacings: 1 one 1"), data);
    EXPECT_THROW_WITH(readNrrd(word), FormatError, word.string(), "expected a number", "'one'");
}

TEST_F(NrrdTest, AxisMinsGiveTheOrigin) {
    const std::string data = bytesOf(ramp(24));
    const fs::path node = floatFile(
        "node.nrrd", with(with(kNoGeometry, "spacings: 2 2 2"), "axis mins: 10 20 nan"), data);
    EXPECT_EQ(readNrrd(node, capture()).geometry().originMm, (Vec3d{10, 20, 0}));
    // Cell-centred axes: the first sample sits half a spacing inside axis min.
    const fs::path cell = floatFile(
        "cell.nrrd",
        with(with(with(kNoGeometry, "spacings: 2 2 2"), "axis mins: 10 20 30"),
             "centers: cell node cell"),
        data);
    EXPECT_EQ(readNrrd(cell, capture()).geometry().originMm, (Vec3d{11, 20, 31}));
}

// ---------------------------------------------------------------------------------------------
// Bad input

TEST_F(NrrdTest, RejectsMissingOrUnreadableFiles) {
    const fs::path missing = path("does-not-exist.nrrd");
    EXPECT_THROW_WITH(readNrrd(missing), IoError, missing.string(), "no such file");
    EXPECT_THROW_WITH(readNrrdHeader(missing), IoError, missing.string(), "no such file");
    EXPECT_THROW_WITH(readNrrd(mDir), IoError, mDir.string(), "directory");
}

TEST_F(NrrdTest, RejectsBadMagic) {
    const fs::path pgm = write("image.nrrd", "P5\n2 2\n255\n\x01\x02\x03\x04");
    EXPECT_THROW_WITH(readNrrd(pgm), FormatError, pgm.string(), "not a NRRD file",
                      "expected magic 'NRRD000X'", "'P5'");
    const fs::path empty = write("empty.nrrd", "");
    EXPECT_THROW_WITH(readNrrd(empty), FormatError, empty.string(), "not a NRRD file",
                      "empty file");
    const fs::path binary = write("binary.nrrd", std::string(200, '\x07'));
    EXPECT_THROW_WITH(readNrrd(binary), FormatError, binary.string(), "not a NRRD file");
    const fs::path future = write("future.nrrd", header(kFloat234, "NRRD0009"));
    EXPECT_THROW_WITH(readNrrd(future), FormatError, future.string(), "unsupported NRRD version",
                      "NRRD0009");
}

TEST_F(NrrdTest, RejectsMissingRequiredFields) {
    const std::string data = bytesOf(ramp(24));
    for (const std::string field : {"type", "dimension", "sizes", "encoding", "endian"}) {
        SCOPED_TRACE(field);
        const fs::path p = floatFile("f.nrrd", without(kFloat234, field + ":"), data);
        EXPECT_THROW_WITH(readNrrd(p), FormatError, p.string(),
                          "missing required field '" + field + "'");
    }
}

TEST_F(NrrdTest, RejectsBadSizesAndDimensions) {
    const std::string data = bytesOf(ramp(24));
    const auto sizes = [&](const std::string& s) {
        return floatFile("s.nrrd", with(without(kFloat234, "sizes"), "sizes: " + s), data);
    };
    fs::path p = sizes("2 0 4");
    EXPECT_THROW_WITH(readNrrd(p), FormatError, p.string(), "sizes must be positive", "'0'");
    p = sizes("2 -3 4");
    EXPECT_THROW_WITH(readNrrd(p), FormatError, p.string(), "sizes must be positive", "'-3'");
    p = sizes("2 3");
    EXPECT_THROW_WITH(readNrrd(p), FormatError, p.string(), "expected 3 sizes", "found 2");
    p = sizes("2 3 4 5");
    EXPECT_THROW_WITH(readNrrd(p), FormatError, p.string(), "expected 3 sizes", "found 4");
    p = sizes("2 3.5 4");
    EXPECT_THROW_WITH(readNrrd(p), FormatError, p.string(), "sizes must be positive", "'3.5'");

    p = floatFile("d2.nrrd",
                  {"type: float", "dimension: 2", "sizes: 4 6", "endian: little",
                   "encoding: raw"},
                  data);
    EXPECT_THROW_WITH(readNrrd(p), FormatError, p.string(), "unsupported dimension",
                      "found dimension 2");
    p = floatFile("d4.nrrd",
                  {"type: float", "dimension: 4", "sizes: 2 2 3 2", "endian: little",
                   "encoding: raw"},
                  data);
    EXPECT_THROW_WITH(readNrrd(p), FormatError, p.string(), "unsupported dimension",
                      "'2 2 3 2'");
    p = floatFile("d0.nrrd", with(without(kFloat234, "dimension"), "dimension: zero"), data);
    EXPECT_THROW_WITH(readNrrd(p), FormatError, p.string(), "dimension", "'zero'");
}

TEST_F(NrrdTest, RejectsTruncatedAndOverlongRawData) {
    const std::string data = bytesOf(ramp(24));
    const fs::path cut = floatFile("cut.nrrd", kFloat234, data.substr(0, 90));
    EXPECT_THROW_WITH(readNrrd(cut), FormatError, cut.string(), "truncated data",
                      "header says 96 bytes of data, file has 90 bytes");
    const fs::path none = floatFile("none.nrrd", kFloat234, "");
    EXPECT_THROW_WITH(readNrrd(none), FormatError, none.string(), "truncated data",
                      "file has 0 bytes");
    const fs::path longer = floatFile("long.nrrd", kFloat234, data + "xxxx");
    EXPECT_THROW_WITH(readNrrd(longer), FormatError, longer.string(),
                      "header says 96 bytes of data, file has 100 bytes");
    // The shared cube with its data cut short (where the authors' volumes are at hand).
    if (fs::is_directory(kTestData)) {
        const std::string cube = slurp(kTestData / "cube3D.A10x.nrrd");
        const fs::path cubeCut = write("cube.nrrd", cube.substr(0, cube.size() - 10));
        EXPECT_THROW_WITH(readNrrd(cubeCut), FormatError, cubeCut.string(),
                          "header says 4000 bytes of data, file has 3990 bytes");
    }
    // A header announcing 4 TB over a 96-byte file fails before any allocation.
    const fs::path huge = floatFile(
        "huge.nrrd", with(without(kFloat234, "sizes"), "sizes: 10000 10000 10000"), data);
    EXPECT_THROW_WITH(readNrrd(huge), FormatError, huge.string(),
                      "header says 4000000000000 bytes of data, file has 96 bytes");
    const fs::path overflow = floatFile(
        "overflow.nrrd",
        with(without(kFloat234, "sizes"), "sizes: 4000000000 4000000000 4000000000"), data);
    EXPECT_THROW_WITH(readNrrd(overflow), FormatError, overflow.string(),
                      "more data than can be addressed");
    // A detached data file that is too short, even with a byte skip.
    write("short.raw", std::string(8, 'x') + data.substr(8));
    const fs::path nhdr = write("short.nhdr", header(with(with(kFloat234, "data file: short.raw"),
                                                          "byte skip: 8")));
    EXPECT_THROW_WITH(readNrrd(nhdr), FormatError, (mDir / "short.raw").string(),
                      "truncated data", "file has 88 bytes");
}

TEST_F(NrrdTest, RejectsUnsupportedEncodings) {
    for (const std::string enc : {"ascii", "text", "txt", "hex", "bzip2", "bz2"}) {
        SCOPED_TRACE(enc);
        const fs::path p =
            floatFile("e.nrrd", with(without(kFloat234, "encoding"), "encoding: " + enc), "1 2");
        EXPECT_THROW_WITH(readNrrd(p), FormatError, p.string(), "unsupported encoding",
                          "'" + enc + "'");
    }
    const fs::path p =
        floatFile("e.nrrd", with(without(kFloat234, "encoding"), "encoding: zstd"), "");
    EXPECT_THROW_WITH(readNrrd(p), FormatError, p.string(), "unknown encoding 'zstd'");
}

TEST_F(NrrdTest, RejectsNonFiniteSamples) {
    std::vector<float> vals = ramp(24);
    vals[0 + 2 * (1 + 3 * 2)] = std::numeric_limits<float>::quiet_NaN();  // voxel (0,1,2)
    const fs::path p = floatFile("nan.nrrd", kFloat234, bytesOf(vals));
    EXPECT_THROW_WITH(readNrrd(p), FormatError, p.string(), "voxel (0,1,2)", "NaN");
    NrrdReadOptions lenient = capture();
    lenient.rejectNonFinite = false;
    EXPECT_TRUE(std::isnan(readNrrd(p, lenient).valueAt({0, 1, 2})));

    std::vector<double> dv(24, 1.0);
    dv[1 + 2 * (2 + 3 * 3)] = -std::numeric_limits<double>::infinity();  // voxel (1,2,3)
    const fs::path d = floatFile("inf.nrrd", with(without(kFloat234, "type"), "type: double"),
                                 bytesOf(dv));
    EXPECT_THROW_WITH(readNrrd(d), FormatError, d.string(), "voxel (1,2,3)", "infinite");

    std::vector<float> gv(72, 0.5f);
    gv[3 * (1 + 2 * (0 + 3 * 1)) + 2] = std::numeric_limits<float>::infinity();  // (1,0,1) z
    const fs::path g = floatFile("grad.nrrd",
                                 {"type: float", "dimension: 4", "sizes: 3 2 3 4",
                                  "spacings: nan 1 1 1", "endian: little", "encoding: raw"},
                                 bytesOf(gv));
    EXPECT_THROW_WITH(readNrrd(g), FormatError, g.string(), "voxel (1,0,1) component 2",
                      "infinite");
}

TEST_F(NrrdTest, RejectsMalformedHeaders) {
    const std::string data = bytesOf(ramp(24));
    const fs::path junk = floatFile("junk.nrrd", with(kFloat234, "hello world"), data);
    EXPECT_THROW_WITH(readNrrd(junk), FormatError, junk.string(), "header line 8",
                      "'hello world'");
    const fs::path twice = floatFile("twice.nrrd", with(kFloat234, "sizes: 2 3 4"), data);
    EXPECT_THROW_WITH(readNrrd(twice), FormatError, twice.string(), "'sizes' is given twice");
    std::string noBlank = "NRRD0004\n";
    for (const std::string& l : kFloat234) noBlank += l + "\n";
    const fs::path nb = write("noblank.nrrd", noBlank);
    EXPECT_THROW_WITH(readNrrd(nb), FormatError, nb.string(), "blank line");
    const fs::path endian =
        floatFile("endian.nrrd", with(without(kFloat234, "endian"), "endian: middle"), data);
    EXPECT_THROW_WITH(readNrrd(endian), FormatError, endian.string(), "'little' or 'big'",
                      "'middle'");
    const fs::path space = floatFile("space.nrrd", with(kFloat234, "space: marsian"), data);
    EXPECT_THROW_WITH(readNrrd(space), FormatError, space.string(), "unknown space");
    const fs::path iso = floatFile("iso.nrrd", with(kFloat234, "isovalue:=high"), data);
    EXPECT_THROW_WITH(readNrrd(iso), FormatError, iso.string(), "isovalue", "'high'");
}

TEST_F(NrrdTest, HeaderDetails) {
    const std::string data = bytesOf(ramp(24));
    // CRLF line ends, comments, key/values with escapes and spaces, an isovalue hint, and a
    // field the reader does not know (warned about, kept).
    std::string text = "NRRD0003\r\n# a comment\r\n";
    for (const std::string& l : kNoGeometry) text += l + "\r\n";
    text += "spacings: 0.5 0.5 0.5\r\nweird field: 3\r\ncontent: a:=b\r\n";
    text += "isovalue:= 42.5\r\nmulti:=one\\ntwo\\\\three\r\nempty:=\r\n\r\n";
    const fs::path p = write("details.nrrd", text + data);
    const Volume v = readNrrd(p, capture());
    ASSERT_TRUE(v.isovalueHint);
    EXPECT_EQ(*v.isovalueHint, 42.5);
    EXPECT_EQ(v.keyValues.at("multi"), "one\ntwo\\three");
    EXPECT_EQ(v.keyValues.at("empty"), "");
    EXPECT_EQ(v.keyValues.count("content"), 0u);
    EXPECT_EQ(v.geometry().spacingMm, (Vec3d{0.5, 0.5, 0.5}));
    EXPECT_TRUE(warned("unknown field 'weird field'"));
    const NrrdHeader h = readNrrdHeader(p, capture());
    EXPECT_EQ(h.fields.at("content"), "a:=b");
    EXPECT_EQ(h.dataOffset, text.size());
    EXPECT_EQ(h.encoding, NrrdEncoding::Raw);
}

}  // namespace
