// Tests for io/reader.hpp and the NRRD, raw, VGI and MetaImage readers of io/formats.hpp:
// fixtures made by hand (or by io::writeNrrd) from an analytic function of (i,j,k), read back
// whole, as overlapping z-slabs in the engine's order, and as arbitrary sub-boxes, compared
// byte for byte; the forward-only limit of compressed data; readWholeVolume against
// io::readNrrd (shared test data included); and every rejected input with its exception type,
// message and file name. Fixtures go to a fresh temporary folder per test.
#include "sharpct/io/formats.hpp"
#include "sharpct/io/nrrd.hpp"
#include "sharpct/io/reader.hpp"

#include "sharpct/error.hpp"

#include "support/expect_throw.hpp"
#include "support/temp_dir.hpp"

#include "support/shared_data.hpp"
#include <gtest/gtest.h>
#include <zlib.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <random>
#include <string>
#include <vector>

namespace fs = std::filesystem;
using namespace sharpct;
using namespace sharpct::io;

namespace {

const fs::path kTestData = SHARPCT_TESTDATA_DIR;

const ScalarType kAllTypes[] = {ScalarType::UInt8,  ScalarType::Int8,   ScalarType::UInt16,
                                ScalarType::Int16,  ScalarType::UInt32, ScalarType::Int32,
                                ScalarType::Float32, ScalarType::Float64};

// An analytic volume: every sample differs from its neighbours, so a misplaced row or plane
// shows; integer types cover their signed range, floats carry fractions.
Volume analytic(const Index3& dims, ScalarType type) {
    GridGeometry g;
    g.dims = dims;
    g.spacingMm = {0.5, 0.75, 1.25};
    g.originMm = {-3.0, 2.5, 10.0};
    Volume v(g, type);
    forEach(g.vertexBox(), [&](const Index3& p) {
        double x = 0;
        if (type == ScalarType::Float32 || type == ScalarType::Float64) {
            x = std::sin(0.3 * p.x) + 0.5 * p.y - 0.25 * p.z + 0.001 * p.x * p.y;
        } else {
            const double range = std::pow(2.0, 8.0 * scalarSize(type));
            const bool isSigned = type == ScalarType::Int8 || type == ScalarType::Int16 ||
                                  type == ScalarType::Int32;
            x = std::fmod(p.x * 3.0 + p.y * 17.0 + p.z * 101.0 + 7.0, std::min(range, 1e6));
            if (isSigned) x -= std::min(range, 1e6) / 2;
        }
        v.setValueAt(p, x);
    });
    return v;
}

bool hostIsLittle() {
    const std::uint16_t one = 1;
    unsigned char b = 0;
    std::memcpy(&b, &one, 1);
    return b == 1;
}

// The samples of `v` as file bytes in the requested byte order.
std::string fileBytes(const Volume& v, bool bigEndian = false) {
    std::string out(reinterpret_cast<const char*>(v.bytes()), v.byteCount());
    const std::size_t size = scalarSize(v.scalarType());
    if (size > 1 && bigEndian == hostIsLittle())
        for (std::size_t i = 0; i < out.size(); i += size)
            std::reverse(out.begin() + static_cast<std::ptrdiff_t>(i),
                         out.begin() + static_cast<std::ptrdiff_t>(i + size));
    return out;
}

// The samples of `box` from `v`, x fastest.
std::vector<std::byte> boxBytes(const Volume& v, const Box& box) {
    const std::size_t size = scalarSize(v.scalarType());
    std::vector<std::byte> out(static_cast<std::size_t>(box.count()) * size);
    std::size_t at = 0;
    const std::size_t row = static_cast<std::size_t>(box.hi.x - box.lo.x) * size;
    for (Index z = box.lo.z; z < box.hi.z; ++z)
        for (Index y = box.lo.y; y < box.hi.y; ++y, at += row)
            std::memcpy(out.data() + at,
                        v.bytes() + static_cast<std::size_t>(
                                        v.geometry().linearVertex({box.lo.x, y, z})) * size,
                        row);
    return out;
}

std::vector<std::byte> readBoxBytes(VolumeReader& r, const Box& box) {
    std::vector<std::byte> out(static_cast<std::size_t>(box.count()) *
                               scalarSize(r.info().type));
    r.readBox(box, out.data());
    return out;
}

// The engine's pattern: z-slabs of `planes` planes, each overlapping the previous by
// `overlap`, in increasing z.
void expectSlabsMatch(VolumeReader& r, const Volume& v, Index planes = 7, Index overlap = 4) {
    const Index3 n = v.dims();
    for (Index z0 = 0;; z0 += planes - overlap) {
        const Index z1 = std::min(n.z, z0 + planes);
        const Box b{{0, 0, z0}, {n.x, n.y, z1}};
        ASSERT_EQ(readBoxBytes(r, b), boxBytes(v, b)) << "slab z " << z0 << ".." << z1;
        if (z1 == n.z) break;
    }
}

// Random boxes anywhere in the grid, in random order (seekable formats only).
void expectRandomBoxesMatch(VolumeReader& r, const Volume& v, int count = 40) {
    std::mt19937 rng(1234);
    const Index3 n = v.dims();
    for (int t = 0; t < count; ++t) {
        Box b;
        for (int d = 0; d < 3; ++d) {
            std::uniform_int_distribution<Index> lo(0, n[d] - 1);
            b.lo[d] = lo(rng);
            std::uniform_int_distribution<Index> hi(b.lo[d] + 1, n[d]);
            b.hi[d] = hi(rng);
        }
        const std::uint64_t before = r.bytesRead();
        ASSERT_EQ(readBoxBytes(r, b), boxBytes(v, b)) << "box " << t;
        EXPECT_EQ(r.bytesRead() - before,
                  static_cast<std::uint64_t>(b.count()) * scalarSize(v.scalarType()));
    }
}

void expectSameGeometry(const GridGeometry& a, const GridGeometry& b) {
    EXPECT_EQ(a.dims, b.dims);
    for (int d = 0; d < 3; ++d) {
        EXPECT_EQ(a.spacingMm[d], b.spacingMm[d]) << "axis " << d;
        EXPECT_EQ(a.originMm[d], b.originMm[d]) << "axis " << d;
    }
}

void expectVolumesEqual(const Volume& a, const Volume& b) {
    expectSameGeometry(a.geometry(), b.geometry());
    ASSERT_EQ(a.scalarType(), b.scalarType());
    ASSERT_EQ(a.byteCount(), b.byteCount());
    EXPECT_EQ(std::memcmp(a.bytes(), b.bytes(), a.byteCount()), 0);
    EXPECT_EQ(a.isovalueHint, b.isovalueHint);
    EXPECT_EQ(a.keyValues, b.keyValues);
    EXPECT_EQ(a.sourcePath, b.sourcePath);
}

const char* metType(ScalarType t) {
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
    return "?";
}

std::string zlibOf(const std::string& data) {
    uLongf n = compressBound(static_cast<uLong>(data.size()));
    std::string out(n, '\0');
    EXPECT_EQ(compress2(reinterpret_cast<Bytef*>(out.data()), &n,
                        reinterpret_cast<const Bytef*>(data.data()),
                        static_cast<uLong>(data.size()), 6),
              Z_OK);
    out.resize(n);
    return out;
}

class ReaderTest : public sharpct_test::TempDirTest {
protected:
    ReaderTest() : TempDirTest("sharpct-reader-test") {}

    std::string write(const std::string& name, const std::string& bytes) const {
        std::ofstream out(file(name), std::ios::binary);
        out.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
        return file(name);
    }

    // A .mha (LOCAL) or .mhd (+ data file) header for `v`, with `extra` lines before
    // ElementType and ElementDataFile.
    std::string metaHeader(const Volume& v, const std::string& dataFile,
                           const std::string& extra = {}, bool msb = false) const {
        const GridGeometry& g = v.geometry();
        char buf[512];
        std::snprintf(buf, sizeof buf,
                      "ObjectType = Image\nNDims = 3\nDimSize = %lld %lld %lld\n"
                      "ElementSpacing = %.17g %.17g %.17g\nOffset = %.17g %.17g %.17g\n"
                      "BinaryData = True\nBinaryDataByteOrderMSB = %s\n",
                      static_cast<long long>(g.dims.x), static_cast<long long>(g.dims.y),
                      static_cast<long long>(g.dims.z), g.spacingMm[0], g.spacingMm[1],
                      g.spacingMm[2], g.originMm[0], g.originMm[1], g.originMm[2],
                      msb ? "True" : "False");
        return std::string(buf) + extra + "ElementType = " + metType(v.scalarType()) +
               "\nElementDataFile = " + dataFile + "\n";
    }

    // A .vgi header for `v` naming `vol`.
    static std::string vgiHeader(const Volume& v, const std::string& vol,
                                 const std::string& typeLines, const std::string& extra = {}) {
        const Index3 n = v.dims();
        const std::string size =
            std::to_string(n.x) + " " + std::to_string(n.y) + " " + std::to_string(n.z);
        char res[128];
        std::snprintf(res, sizeof res, "%.17g %.17g %.17g", v.geometry().spacingMm[0],
                      v.geometry().spacingMm[1], v.geometry().spacingMm[2]);
        return "{volume1}\n[representation]\nsize = " + size + "\n" + typeLines +
               "[file1]\nSkipHeader = 0\nFileFormat = raw\nSize = " + size + "\nName = " + vol +
               "\n" + extra + "{volumeprimitive12}\n[geometry]\nstatus = visible\nresolution = " +
               res + "\nunit = mm\n[description]\ntext = a test volume\n";
    }
};

// ---------------------------------------------------------------------------------------------
// NRRD

TEST_F(ReaderTest, NrrdRawEveryTypeWholeSlabsAndBoxes) {
    for (ScalarType t : kAllTypes) {
        SCOPED_TRACE(scalarTypeName(t));
        Volume v = analytic({13, 11, 29}, t);
        v.isovalueHint = 1.5;
        v.keyValues["note"] = "made by reader_test";
        const std::string p = file(std::string("v_") + scalarTypeName(t) + ".nrrd");
        writeNrrd(p, v);

        auto r = openVolume(p);
        EXPECT_EQ(r->info().format, "nrrd");
        EXPECT_EQ(r->info().type, t);
        EXPECT_EQ(r->info().sourcePath, p);
        EXPECT_EQ(r->info().isovalueHint, 1.5);
        EXPECT_EQ(r->info().keyValues.at("note"), "made by reader_test");
        expectSameGeometry(r->info().geometry, v.geometry());
        EXPECT_EQ(r->bytesRead(), 0u);

        const Box all = v.geometry().vertexBox();
        EXPECT_EQ(readBoxBytes(*r, all), boxBytes(v, all));
        EXPECT_EQ(r->bytesRead(), v.byteCount());
        expectSlabsMatch(*r, v);
        expectRandomBoxesMatch(*r, v);
    }
}

TEST_F(ReaderTest, NrrdGzipEveryTypeWholeAndSlabs) {
    for (ScalarType t : kAllTypes) {
        SCOPED_TRACE(scalarTypeName(t));
        const Volume v = analytic({13, 11, 40}, t);
        const std::string p = file(std::string("g_") + scalarTypeName(t) + ".nrrd");
        NrrdWriteOptions wo;
        wo.encoding = NrrdEncoding::Gzip;
        writeNrrd(p, v, wo);

        {
            auto r = openVolume(p);
            EXPECT_EQ(r->info().format, "nrrd-gzip");
            const Box all = v.geometry().vertexBox();
            EXPECT_EQ(readBoxBytes(*r, all), boxBytes(v, all));
            EXPECT_GT(r->bytesRead(), 0u);
            EXPECT_LE(r->bytesRead(), fs::file_size(p));
        }
        {
            auto r = openVolume(p);
            expectSlabsMatch(*r, v);
        }
        {
            // Slabs of 20 planes overlapping by the full allowance.
            auto r = openVolume(p);
            expectSlabsMatch(*r, v, 20, kMaxBackPlanes);
        }
    }
}

TEST_F(ReaderTest, GzipSubBoxesForwardAndTheBackLimit) {
    const Volume v = analytic({9, 8, 50}, ScalarType::UInt16);
    const std::string p = file("g.nrrd");
    NrrdWriteOptions wo;
    wo.encoding = NrrdEncoding::Gzip;
    writeNrrd(p, v, wo);

    auto r = openVolume(p);
    // Boxes narrower than the plane, skipping planes forward, and reaching back within limits.
    const Box boxes[] = {{{1, 2, 3}, {7, 8, 10}},
                         {{0, 0, 20}, {9, 8, 30}},
                         {{2, 1, 30 - kMaxBackPlanes}, {5, 6, 31}},
                         {{0, 0, 31}, {9, 8, 50}}};
    for (const Box& b : boxes) ASSERT_EQ(readBoxBytes(*r, b), boxBytes(v, b));

    // Everything before plane 50 - 16 = 34 is gone now: going further back restarts the
    // stream (a second pass, as the statistics pass does), still giving the right samples.
    const Box back{{0, 0, 33}, {9, 8, 40}};
    EXPECT_EQ(readBoxBytes(*r, back), boxBytes(v, back));
    const Box ok{{0, 0, 34}, {9, 8, 50}};
    EXPECT_EQ(readBoxBytes(*r, ok), boxBytes(v, ok));
}

TEST_F(ReaderTest, NrrdBigEndianDetachedAndSkips) {
    const Volume v = analytic({6, 5, 9}, ScalarType::UInt16);
    const std::string hdr =
        "NRRD0004\ntype: unsigned short\ndimension: 3\nsizes: 6 5 9\nspacings: 0.5 0.75 1.25\n"
        "endian: big\nencoding: raw\n";
    // Attached, big-endian.
    const std::string a = write("be.nrrd", hdr + "\n" + fileBytes(v, true));
    auto r = openVolume(a);
    const Box all = v.geometry().vertexBox();
    EXPECT_EQ(readBoxBytes(*r, all), boxBytes(v, all));
    expectRandomBoxesMatch(*r, v);

    // Detached, with line skip and byte skip before the data.
    write("be.dat", "two\nlines\n" + std::string(5, 'x') + fileBytes(v, true));
    const std::string d =
        write("be.nhdr", hdr + "data file: be.dat\nline skip: 2\nbyte skip: 5\n\n");
    auto rd = openVolume(d);
    EXPECT_EQ(readBoxBytes(*rd, all), boxBytes(v, all));
    expectRandomBoxesMatch(*rd, v);
    EXPECT_EQ(readWholeVolume(*rd).valueAt({5, 4, 8}), v.valueAt({5, 4, 8}));
}

TEST_F(ReaderTest, ReadWholeVolumeEqualsReadNrrd) {
    SHARPCT_REQUIRE_SHARED_DATA();
    NrrdReadOptions quiet;
    quiet.warn = [](const std::string&) {};
    int checked = 0;
    for (const fs::directory_entry& e : fs::directory_iterator(kTestData)) {
        const std::string name = e.path().filename().string();
        if (e.path().extension() != ".nrrd" || name.find(".grad.") != std::string::npos)
            continue;
        SCOPED_TRACE(name);
        auto r = openVolume(e.path().string());
        expectVolumesEqual(readWholeVolume(*r), readNrrd(e.path(), quiet));
        ++checked;
    }
    EXPECT_GT(checked, 10);

    for (NrrdEncoding enc : {NrrdEncoding::Raw, NrrdEncoding::Gzip}) {
        Volume v = analytic({17, 3, 21}, ScalarType::Float32);
        v.isovalueHint = 0.25;
        v.keyValues["k"] = "v";
        NrrdWriteOptions wo;
        wo.encoding = enc;
        const std::string p = file(enc == NrrdEncoding::Gzip ? "g.nrrd" : "r.nrrd");
        writeNrrd(p, v, wo);
        auto r = openVolume(p);
        expectVolumesEqual(readWholeVolume(*r), readNrrd(p));
    }
}

TEST_F(ReaderTest, NrrdBadInput) {
    const Volume v = analytic({4, 3, 5}, ScalarType::Float32);
    const std::string raw = file("r.nrrd");
    writeNrrd(raw, v);

    // Missing file.
    EXPECT_THROW_WITH(openVolume(file("none.nrrd")), IoError, file("none.nrrd"), "no such file");
    // Truncated raw data: found at open time.
    const std::string cut = write("cut.nrrd", [&] {
        std::ifstream in(raw, std::ios::binary);
        std::string s((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
        return s.substr(0, s.size() - 7);
    }());
    EXPECT_THROW_WITH(openVolume(cut), FormatError, cut, "truncated data", "header says 240");
    // A header that announces less than the file holds.
    const std::string longer = write("long.nrrd", [&] {
        std::ifstream in(raw, std::ios::binary);
        return std::string((std::istreambuf_iterator<char>(in)),
                           std::istreambuf_iterator<char>()) + "extra";
    }());
    EXPECT_THROW_WITH(openVolume(longer), FormatError, longer, "header says 240 bytes",
                      "file has 245");
    // Unsupported encoding.
    const std::string bz = write("bz.nrrd", "NRRD0004\ntype: float\ndimension: 3\nsizes: 4 3 5\n"
                                            "endian: little\nencoding: bzip2\n\n");
    EXPECT_THROW_WITH(openVolume(bz), FormatError, bz, "unsupported encoding", "bzip2");
    // Unsupported type.
    const std::string i64 = write("i64.nrrd", "NRRD0004\ntype: int64\ndimension: 3\n"
                                              "sizes: 4 3 5\nendian: little\nencoding: raw\n\n");
    EXPECT_THROW_WITH(openVolume(i64), FormatError, i64, "unsupported type");
    // Vector volumes are for readNrrd: a 3 x 4 x 3 x 5 field made here.
    Volume vec({{4, 3, 5}, {1.0, 1.0, 1.0}, {0.0, 0.0, 0.0}}, ScalarType::Float32, 3);
    const std::string grad = file("grad.nrrd");
    writeNrrd(grad, vec);
    EXPECT_THROW_WITH(openVolume(grad), FormatError, grad, "vector volume");
    // A detached header naming a missing data file.
    const std::string lost = write("lost.nhdr", "NRRD0004\ntype: float\ndimension: 3\n"
                                                "sizes: 4 3 5\nendian: little\nencoding: raw\n"
                                                "data file: lost.raw\n\n");
    EXPECT_THROW_WITH(openVolume(lost), IoError, "lost.raw", "no such file", lost);
    // A box outside the grid is the caller's mistake.
    auto r = openVolume(raw);
    std::vector<float> buf(200);
    EXPECT_THROW_WITH(r->readBox({{0, 0, 0}, {5, 3, 5}}, buf.data()), ValueError, raw,
                      "not inside the grid");
}

TEST_F(ReaderTest, NrrdGzipTruncatedOrLongerStream) {
    const Volume v = analytic({16, 16, 40}, ScalarType::Float32);
    NrrdWriteOptions wo;
    wo.encoding = NrrdEncoding::Gzip;
    wo.gzipLevel = 0;  // stored blocks: the cut lands at a predictable plane
    const std::string p = file("g.nrrd");
    writeNrrd(p, v, wo);
    const auto size = fs::file_size(p);
    fs::resize_file(p, size - 16 * 16 * 4 * 10);  // about the last ten planes

    auto r = openVolume(p);  // found only when reached
    const Box early{{0, 0, 0}, {16, 16, 20}};
    EXPECT_EQ(readBoxBytes(*r, early), boxBytes(v, early));
    std::vector<float> buf(16 * 16 * 40);
    EXPECT_THROW_WITH(r->readBox({{0, 0, 20}, {16, 16, 40}}, buf.data()), FormatError, p,
                      "gzip stream ends early", "truncated file", "in plane 30 of 40");

    // A stream holding more than the header says: caught at the end of the last plane.
    Volume more = analytic({16, 16, 41}, ScalarType::Float32);
    const std::string m = file("more.nrrd");
    writeNrrd(m, more, wo);
    {
        std::fstream f(m, std::ios::in | std::ios::out | std::ios::binary);
        std::string s((std::istreambuf_iterator<char>(f)), std::istreambuf_iterator<char>());
        const std::size_t at = s.find("sizes: 16 16 41");
        ASSERT_NE(at, std::string::npos);
        f.seekp(static_cast<std::streamoff>(at));
        f.write("sizes: 16 16 40", 15);
    }
    auto rm = openVolume(m);
    EXPECT_THROW_WITH(rm->readBox({{0, 0, 0}, {16, 16, 40}}, buf.data()), FormatError, m,
                      "header says 40960 bytes of data", "gzip stream holds 41984");
    // Once broken, always broken: the planes already inflated are not served either.
    EXPECT_THROW_WITH(rm->readBox({{0, 0, 39}, {16, 16, 40}}, buf.data()), FormatError, m,
                      "gzip stream holds 41984");
}

TEST_F(ReaderTest, NanAndInfAreRejectedPerBox) {
    Volume v = analytic({6, 5, 7}, ScalarType::Float32);
    v.setValueAt({2, 3, 4}, std::numeric_limits<double>::quiet_NaN());
    Volume d = analytic({6, 5, 7}, ScalarType::Float64);
    d.setValueAt({5, 0, 1}, std::numeric_limits<double>::infinity());
    const std::string pf = file("nan.nrrd"), pd = file("inf.nrrd"), pg = file("nan-gz.nrrd");
    writeNrrd(pf, v);
    writeNrrd(pd, d);
    NrrdWriteOptions wo;
    wo.encoding = NrrdEncoding::Gzip;
    writeNrrd(pg, v, wo);

    auto r = openVolume(pf);
    const Box clean{{0, 0, 0}, {6, 5, 4}};
    EXPECT_EQ(readBoxBytes(*r, clean), boxBytes(v, clean));
    std::vector<double> buf(6 * 5 * 7);
    // Global voxel coordinates, whatever the box.
    EXPECT_THROW_WITH(r->readBox({{1, 2, 3}, {4, 5, 6}}, buf.data()), FormatError, pf,
                      "voxel (2,3,4)", "NaN");
    auto rd = openVolume(pd);
    EXPECT_THROW_WITH(rd->readBox(d.geometry().vertexBox(), buf.data()), FormatError, pd,
                      "voxel (5,0,1)", "infinite");
    auto rg = openVolume(pg);
    EXPECT_THROW_WITH(readWholeVolume(*rg), FormatError, pg, "voxel (2,3,4)", "NaN");
    // The same check, directly.
    float three[3] = {1.0f, 2.0f, std::numeric_limits<float>::quiet_NaN()};
    EXPECT_THROW_WITH(checkFiniteSamples({{10, 20, 30}, {13, 21, 31}}, three,
                                         ScalarType::Float32, "src"),
                      FormatError, "src", "voxel (12,20,30)");
    EXPECT_NO_THROW(checkFiniteSamples({{0, 0, 0}, {3, 1, 1}}, three, ScalarType::UInt8, "src"));
}

// ---------------------------------------------------------------------------------------------
// Raw

TEST_F(ReaderTest, RawEveryTypeAndBigEndian) {
    for (ScalarType t : kAllTypes) {
        for (bool big : {false, true}) {
            SCOPED_TRACE(std::string(scalarTypeName(t)) + (big ? " big" : " little"));
            const Volume v = analytic({12, 7, 19}, t);
            const std::string p = write("v.bin", std::string(100, '#') + fileBytes(v, big));
            RawOptions raw;
            raw.dims = v.dims();
            raw.type = t;
            raw.spacingMm = v.geometry().spacingMm;
            raw.originMm = v.geometry().originMm;
            raw.offsetBytes = 100;
            raw.bigEndian = big;
            auto r = openVolume(p, raw);
            EXPECT_EQ(r->info().format, "raw");
            EXPECT_EQ(r->info().type, t);
            expectSameGeometry(r->info().geometry, v.geometry());
            const Box all = v.geometry().vertexBox();
            EXPECT_EQ(readBoxBytes(*r, all), boxBytes(v, all));
            EXPECT_EQ(r->bytesRead(), v.byteCount());
            expectSlabsMatch(*r, v);
            expectRandomBoxesMatch(*r, v, 15);
        }
    }
}

TEST_F(ReaderTest, RawBadInput) {
    const Volume v = analytic({4, 4, 4}, ScalarType::UInt16);
    RawOptions raw;
    raw.dims = {4, 4, 4};
    raw.type = ScalarType::UInt16;
    EXPECT_THROW_WITH(openVolume(file("none.vol"), raw), IoError, file("none.vol"),
                      "no such file");
    const std::string shortFile = write("short.vol", fileBytes(v).substr(0, 100));
    EXPECT_THROW_WITH(openVolume(shortFile, raw), FormatError, shortFile,
                      "truncated: needs 128 bytes", "file has 100");
    const std::string longFile = write("long.vol", fileBytes(v) + "xx");
    EXPECT_THROW_WITH(openVolume(longFile, raw), FormatError, longFile, "file has 130 bytes",
                      "raw options", "describe 128");
    raw.offsetBytes = 2;  // the same file, described right
    EXPECT_NO_THROW(openVolume(longFile, raw));
    RawOptions bad = raw;
    bad.dims = {4, 0, 4};
    EXPECT_THROW_WITH(openVolume(longFile, bad), ValueError, longFile, "dimensions");
    bad = raw;
    bad.spacingMm = {1.0, -1.0, 1.0};
    EXPECT_THROW_WITH(openVolume(longFile, bad), ValueError, longFile, "spacing");
    // Without options a .raw needs its .nhdr.
    const std::string bare = write("bare.raw", fileBytes(v));
    EXPECT_THROW_WITH(openVolume(bare), FormatError, bare, "--raw-dims", "bare.nhdr");
}

TEST_F(ReaderTest, RawWithNhdrBesideIt) {
    const Volume v = analytic({5, 6, 7}, ScalarType::Int16);
    const std::string p = write("scan.raw", fileBytes(v));
    write("scan.nhdr", "NRRD0004\ntype: short\ndimension: 3\nsizes: 5 6 7\nendian: little\n"
                       "encoding: raw\nspacings: 0.5 0.75 1.25\ndata file: scan.raw\n\n");
    auto r = openVolume(p);
    EXPECT_EQ(r->info().format, "nrrd");
    EXPECT_EQ(readBoxBytes(*r, v.geometry().vertexBox()), boxBytes(v, v.geometry().vertexBox()));
}

// ---------------------------------------------------------------------------------------------
// VGI

TEST_F(ReaderTest, VgiTypesSlabsAndBoxes) {
    struct Case {
        ScalarType type;
        std::string typeLines;
    };
    const Case cases[] = {
        {ScalarType::UInt16, "datatype = unsigned integer\nbitsperelement = 16\n"},
        {ScalarType::Int16, "datatype = signed integer\nbitsperelement = 16\n"},
        {ScalarType::UInt8, "datatype = unsigned integer\nbitsperelement = 8\n"},
        {ScalarType::Float32, "datatype = float\nbitsperelement = 32\n"},
        {ScalarType::Float64, "datatype = float\nbitsperelement = 64\n"},
        {ScalarType::Int32, "datatype = signed integer\nbitsperelement = 32\n"},
    };
    for (const Case& c : cases) {
        SCOPED_TRACE(scalarTypeName(c.type));
        const Volume v = analytic({11, 9, 23}, c.type);
        write("part.vol", fileBytes(v));
        const std::string p = write("part.vgi", vgiHeader(v, "part.vol", c.typeLines));
        auto r = openVolume(p);
        EXPECT_EQ(r->info().format, "vgi");
        EXPECT_EQ(r->info().type, c.type);
        EXPECT_EQ(r->info().geometry.dims, v.dims());
        EXPECT_EQ(r->info().geometry.spacingMm, v.geometry().spacingMm);
        const Box all = v.geometry().vertexBox();
        EXPECT_EQ(readBoxBytes(*r, all), boxBytes(v, all));
        expectSlabsMatch(*r, v);
        expectRandomBoxesMatch(*r, v, 15);
    }
}

TEST_F(ReaderTest, VgiLiberalForms) {
    // [file1] only, with an explicit C type name, mixed case, an offset, big-endian data,
    // spacing in micrometres, and a data file in a subfolder.
    const Volume v = analytic({7, 6, 5}, ScalarType::UInt16);
    fs::create_directories(mDir / "data");
    write("data/scan.vol", std::string(64, '\0') + fileBytes(v, true));
    const std::string p = write(
        "scan.VGI", "{volume1}\n[FILE1]\nFILEFORMAT = RAW\nsize = 7 6 5\nname = data/scan.vol\n"
                    "Datatype = Unsigned Short\nBitsPerElement = 16\nOffset = 64\n"
                    "Endian = big\n[Geometry]\nResolution = 500 750 1250\nUnit = um\n");
    auto r = openVolume(p);
    EXPECT_EQ(r->info().type, ScalarType::UInt16);
    EXPECT_EQ(r->info().geometry.spacingMm, (Vec3d{0.5, 0.75, 1.25}));
    EXPECT_EQ(readBoxBytes(*r, v.geometry().vertexBox()), boxBytes(v, v.geometry().vertexBox()));
}

TEST_F(ReaderTest, VgiBadInput) {
    const Volume v = analytic({4, 3, 2}, ScalarType::UInt16);
    const std::string types = "datatype = unsigned integer\nbitsperelement = 16\n";
    EXPECT_THROW_WITH(openVolume(file("none.vgi")), IoError, file("none.vgi"), "no such file");

    // Names a .vol that is not there.
    const std::string lost = write("lost.vgi", vgiHeader(v, "lost.vol", types));
    EXPECT_THROW_WITH(openVolume(lost), IoError, "lost.vol", "no such file", lost);

    write("v.vol", fileBytes(v));
    // Contradictory sizes.
    std::string h = vgiHeader(v, "v.vol", types);
    h.replace(h.find("Size = 4 3 2"), 12, "Size = 4 3 3");
    const std::string sizes = write("sizes.vgi", h);
    EXPECT_THROW_WITH(openVolume(sizes), FormatError, sizes, "contradictory", "size");
    // Contradictory types between the sections.
    const std::string ctype =
        write("ctype.vgi", vgiHeader(v, "v.vol", types, "Datatype = float\n"));
    EXPECT_THROW_WITH(openVolume(ctype), FormatError, ctype, "contradictory", "datatype");
    // A type name and a width that disagree.
    const std::string bits = write(
        "bits.vgi", vgiHeader(v, "v.vol", "datatype = unsigned short\nbitsperelement = 8\n"));
    EXPECT_THROW_WITH(openVolume(bits), FormatError, bits, "contradictory", "bitsperelement");
    // A key given twice with different values.
    const std::string twice = write("twice.vgi", vgiHeader(v, "v.vol", types, "Name = w.vol\n"));
    EXPECT_THROW_WITH(openVolume(twice), FormatError, twice, "contradictory", "Name");
    // Unsupported type and file format.
    const std::string i64 = write(
        "i64.vgi", vgiHeader(v, "v.vol", "datatype = unsigned integer\nbitsperelement = 64\n"));
    EXPECT_THROW_WITH(openVolume(i64), FormatError, i64, "unsupported type");
    const std::string fmt = write("fmt.vgi", [&] {
        std::string s = vgiHeader(v, "v.vol", types);
        s.replace(s.find("FileFormat = raw"), 16, "FileFormat = zip");
        return s;
    }());
    EXPECT_THROW_WITH(openVolume(fmt), FormatError, fmt, "unsupported file format", "zip");
    // The .vol is shorter or longer than described.
    write("short.vol", fileBytes(v).substr(0, 10));
    const std::string cut = write("cut.vgi", vgiHeader(v, "short.vol", types));
    EXPECT_THROW_WITH(openVolume(cut), FormatError, "short.vol", "truncated: needs 48 bytes",
                      "file has 10");
    write("long.vol", fileBytes(v) + "x");
    const std::string lng = write("lng.vgi", vgiHeader(v, "long.vol", types));
    EXPECT_THROW_WITH(openVolume(lng), FormatError, "long.vol", "file has 49 bytes", lng);
    // No size at all; not a text file.
    const std::string nosize = write("nosize.vgi", "[file1]\nName = v.vol\n");
    EXPECT_THROW_WITH(openVolume(nosize), FormatError, nosize, "missing the volume size");
    const std::string bin = write("bin.vgi", std::string("\0\1\2\3", 4));
    EXPECT_THROW_WITH(openVolume(bin), FormatError, bin, "not a .vgi header");
}

// ---------------------------------------------------------------------------------------------
// MetaImage

TEST_F(ReaderTest, MetaImageLocalAndDetachedEveryType) {
    for (ScalarType t : kAllTypes) {
        SCOPED_TRACE(scalarTypeName(t));
        Volume v = analytic({10, 9, 21}, t);
        const std::string mha = write(
            "v.mha", metaHeader(v, "LOCAL", "Isovalue = 2.5\nScanner = XT H 225\n") +
                         fileBytes(v));
        auto r = openVolume(mha);
        EXPECT_EQ(r->info().format, "mha");
        EXPECT_EQ(r->info().type, t);
        EXPECT_EQ(r->info().isovalueHint, 2.5);
        EXPECT_EQ(r->info().keyValues.at("Scanner"), "XT H 225");
        expectSameGeometry(r->info().geometry, v.geometry());
        const Box all = v.geometry().vertexBox();
        EXPECT_EQ(readBoxBytes(*r, all), boxBytes(v, all));
        expectSlabsMatch(*r, v);
        expectRandomBoxesMatch(*r, v, 15);

        write("v.raw", fileBytes(v));
        const std::string mhd = write("v.mhd", metaHeader(v, "v.raw"));
        auto rd = openVolume(mhd);
        EXPECT_EQ(readBoxBytes(*rd, all), boxBytes(v, all));
        expectRandomBoxesMatch(*rd, v, 15);
    }
}

TEST_F(ReaderTest, MetaImageBigEndianHeaderSizeAndTransform) {
    const Volume v = analytic({6, 5, 4}, ScalarType::UInt16);
    const Box all = v.geometry().vertexBox();
    // MSB data, a skipped prefix in the data file, ElementSize instead of ElementSpacing.
    write("p.raw", std::string(33, 'h') + fileBytes(v, true));
    std::string h = metaHeader(v, "p.raw", "HeaderSize = 33\n", true);
    h.replace(h.find("ElementSpacing"), 14, "ElementSize");
    auto r = openVolume(write("p.mhd", h));
    EXPECT_EQ(r->info().geometry.spacingMm, v.geometry().spacingMm);
    EXPECT_EQ(readBoxBytes(*r, all), boxBytes(v, all));
    // HeaderSize = -1: the data are the last bytes of the file.
    write("e.raw", std::string(17, 'h') + fileBytes(v));
    auto re = openVolume(write("e.mhd", metaHeader(v, "e.raw", "HeaderSize = -1\n")));
    EXPECT_EQ(readBoxBytes(*re, all), boxBytes(v, all));
    // A rotation is kept: the triples are the directions of grid x, y, z.
    auto rt = openVolume(write(
        "t.mha", metaHeader(v, "LOCAL", "TransformMatrix = 0 1 0 -1 0 0 0 0 1\n") + fileBytes(v)));
    EXPECT_EQ(readBoxBytes(*rt, all), boxBytes(v, all));
    EXPECT_EQ(rt->info().geometry.directions[0], (Vec3d{0, 1, 0}));
    EXPECT_EQ(rt->info().geometry.directions[1], (Vec3d{-1, 0, 0}));
    EXPECT_EQ(rt->info().geometry.directions[2], (Vec3d{0, 0, 1}));
}

TEST_F(ReaderTest, MetaImageZlibSlabsAndTheBackLimit) {
    for (ScalarType t : {ScalarType::UInt16, ScalarType::Float32}) {
        SCOPED_TRACE(scalarTypeName(t));
        const Volume v = analytic({12, 10, 45}, t);
        const std::string z = zlibOf(fileBytes(v));
        const std::string p = write(
            "z.mha", metaHeader(v, "LOCAL",
                                "CompressedData = True\nCompressedDataSize = " +
                                    std::to_string(z.size()) + "\n") +
                         z);
        {
            auto r = openVolume(p);
            EXPECT_EQ(readBoxBytes(*r, v.geometry().vertexBox()),
                      boxBytes(v, v.geometry().vertexBox()));
            EXPECT_GT(r->bytesRead(), 0u);
            EXPECT_LE(r->bytesRead(), z.size());
        }
        {
            auto r = openVolume(p);
            expectSlabsMatch(*r, v);
            // A second pass from the top restarts the stream.
            const Box first{{0, 0, 0}, {1, 1, 1}};
            EXPECT_EQ(readBoxBytes(*r, first), boxBytes(v, first));
        }
        // Separate data file, no CompressedDataSize.
        write("z.zraw", z);
        auto rd = openVolume(write("z.mhd", metaHeader(v, "z.zraw", "CompressedData = True\n")));
        expectSlabsMatch(*rd, v, 10, 3);
    }
}

TEST_F(ReaderTest, MetaImageBadInput) {
    const Volume v = analytic({4, 3, 5}, ScalarType::Float32);
    EXPECT_THROW_WITH(openVolume(file("none.mha")), IoError, file("none.mha"), "no such file");

    // Truncated raw data and a header that lies about the sizes.
    const std::string cut =
        write("cut.mha", metaHeader(v, "LOCAL") + fileBytes(v).substr(0, 200));
    EXPECT_THROW_WITH(openVolume(cut), FormatError, cut, "truncated: needs", "file has");
    const std::string lng = write("long.mha", metaHeader(v, "LOCAL") + fileBytes(v) + "zz");
    EXPECT_THROW_WITH(openVolume(lng), FormatError, lng, "file has", "describes");
    // Truncated zlib stream: reported in the plane where it ends.
    const std::string z = zlibOf(fileBytes(analytic({4, 3, 5}, ScalarType::Float32)));
    const std::string zc = write("zcut.mha", metaHeader(v, "LOCAL", "CompressedData = True\n") +
                                                 z.substr(0, z.size() / 2));
    auto r = openVolume(zc);
    std::vector<float> buf(60);
    EXPECT_THROW_WITH(r->readBox(v.geometry().vertexBox(), buf.data()), FormatError, zc,
                      "zlib stream ends early", "in plane");
    const std::string zs = write(
        "zsize.mha",
        metaHeader(v, "LOCAL", "CompressedData = True\nCompressedDataSize = 100000\n") + z);
    EXPECT_THROW_WITH(openVolume(zs), FormatError, zs, "truncated", "CompressedDataSize");
    // Corrupt zlib data.
    const std::string zx = write("zbad.mha", metaHeader(v, "LOCAL", "CompressedData = True\n") +
                                                 std::string(300, 'x'));
    auto rx = openVolume(zx);
    EXPECT_THROW_WITH(rx->readBox(v.geometry().vertexBox(), buf.data()), FormatError, zx,
                      "corrupt zlib data");

    // Unsupported layouts and types.
    const std::string list = write("list.mhd", metaHeader(v, "LIST"));
    EXPECT_THROW_WITH(openVolume(list), FormatError, list, "LIST", "not supported");
    const std::string chan = write(
        "chan.mha", metaHeader(v, "LOCAL", "ElementNumberOfChannels = 3\n") + fileBytes(v));
    EXPECT_THROW_WITH(openVolume(chan), FormatError, chan, "ElementNumberOfChannels", "1 channel");
    std::string h2 = metaHeader(v, "LOCAL");
    h2.replace(h2.find("NDims = 3"), 9, "NDims = 2");
    const std::string nd = write("nd.mha", h2 + fileBytes(v));
    EXPECT_THROW_WITH(openVolume(nd), FormatError, nd, "NDims must be 3");
    std::string h3 = metaHeader(v, "LOCAL");
    h3.replace(h3.find("MET_FLOAT"), 9, "MET_LONG_LONG");
    const std::string ll = write("ll.mha", h3 + fileBytes(v));
    EXPECT_THROW_WITH(openVolume(ll), FormatError, ll, "unsupported element type",
                      "MET_LONG_LONG");
    std::string h4 = metaHeader(v, "LOCAL");
    h4.replace(h4.find("BinaryData = True"), 17, "BinaryData = False");
    const std::string ascii = write("ascii.mha", h4 + "1 2 3\n");
    EXPECT_THROW_WITH(openVolume(ascii), FormatError, ascii, "BinaryData");
    const std::string noData = write("nodata.mhd", metaHeader(v, "gone.raw"));
    EXPECT_THROW_WITH(openVolume(noData), IoError, "gone.raw", "no such file", noData);
    const std::string notMeta = write("not.mha", std::string("\x89PNG\r\n\x1a\n\0\0", 10));
    EXPECT_THROW_WITH(openVolume(notMeta), FormatError, notMeta);
    // NaN in float data.
    Volume nan = v;
    nan.setValueAt({3, 2, 4}, std::numeric_limits<double>::quiet_NaN());
    const std::string pn = write("nan.mha", metaHeader(nan, "LOCAL") + fileBytes(nan));
    auto rn = openVolume(pn);
    EXPECT_THROW_WITH(readWholeVolume(*rn), FormatError, pn, "voxel (3,2,4)", "NaN");
}

// ---------------------------------------------------------------------------------------------
// Dispatch

TEST_F(ReaderTest, DispatchByExtension) {
    const Volume v = analytic({3, 3, 3}, ScalarType::UInt8);
    writeNrrd(file("UPPER.NRRD"), v);
    EXPECT_EQ(openVolume(file("UPPER.NRRD"))->info().format, "nrrd");
    EXPECT_THROW_WITH(openVolume(file("missing.xyz")), IoError, file("missing.xyz"),
                      "no such file");
    const std::string unknown = write("v.xyz", "hello");
    EXPECT_THROW_WITH(openVolume(unknown), FormatError, unknown, "unknown volume format",
                      "supported", ".nrrd", ".mha", ".vgi", ".h5", ".tif");
    EXPECT_THROW_WITH(openVolume(""), ValueError, "no input");
    EXPECT_THROW_WITH(openVolume(file("none.h5") + ":/volume"), IoError, file("none.h5"),
                      "no such file");
}

TEST_F(ReaderTest, DispatchToTiffStacks) {
    // A folder and a glob are TIFF stacks whatever their names; a missing one is reported by
    // the TIFF reader, naming it.
    fs::create_directories(mDir / "empty");
    EXPECT_THROW(openVolume(file("empty")), Error);
    EXPECT_THROW(openVolume(file("slice_*.tif")), Error);
    try {
        openVolume(file("gone.tiff"));
        ADD_FAILURE() << "no exception";
    } catch (const Error& e) {
        EXPECT_NE(std::string(e.what()).find("gone.tiff"), std::string::npos) << e.what();
    }
}

}  // namespace
