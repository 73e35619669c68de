// Tests for io/writer.hpp and the NRRD, raw and MetaImage writers of io/formats.hpp: the
// format from a path or a name; every type written slab by slab (uneven slabs) and read back
// through openVolume and, for NRRD, io::readNrrd; writer misuse; and convertVolume round trips
// (NRRD -> raw -> MHA -> NRRD byte-identical, geometry and hints kept), its temporary files and
// its clean-up on failure. Fixtures go to a fresh temporary folder per test.
#include "sharpct/io/formats.hpp"
#include "sharpct/io/nrrd.hpp"
#include "sharpct/io/reader.hpp"
#include "sharpct/io/writer.hpp"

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
#include <limits>
#include <set>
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

Volume analytic(const Index3& dims, ScalarType type) {
    GridGeometry g;
    g.dims = dims;
    g.spacingMm = {0.1, 0.2, 0.30000000000000004};  // %.17g must carry the last bit
    g.originMm = {-1.5, 1.0 / 3.0, 7.0};
    Volume v(g, type);
    forEach(g.vertexBox(), [&](const Index3& p) {
        double x = 0;
        if (type == ScalarType::Float32 || type == ScalarType::Float64) {
            x = std::cos(0.2 * p.x) * 100.0 + p.y / 3.0 - 0.125 * p.z;
        } else {
            const double range = std::min(std::pow(2.0, 8.0 * scalarSize(type)), 1e6);
            const bool isSigned = type == ScalarType::Int8 || type == ScalarType::Int16 ||
                                  type == ScalarType::Int32;
            x = std::fmod(p.x * 5.0 + p.y * 37.0 + p.z * 211.0 + 3.0, range);
            if (isSigned) x -= range / 2;
        }
        v.setValueAt(p, x);
    });
    return v;
}

VolumeInfo infoOf(const Volume& v) {
    VolumeInfo info;
    info.geometry = v.geometry();
    info.type = v.scalarType();
    info.isovalueHint = v.isovalueHint;
    info.keyValues = v.keyValues;
    return info;
}

// Write `v` through `w` in uneven slabs (1, 2, 3, ... planes).
void writeInSlabs(VolumeWriter& w, const Volume& v) {
    const Index3 n = v.dims();
    const std::size_t plane = static_cast<std::size_t>(n.x * n.y) * scalarSize(v.scalarType());
    Index z0 = 0;
    for (Index step = 1; z0 < n.z; ++step) {
        const Index z1 = std::min(n.z, z0 + step);
        w.writeSlab(z0, z1, v.bytes() + static_cast<std::size_t>(z0) * plane);
        z0 = z1;
    }
    w.close();
}

void expectSameGeometry(const GridGeometry& a, const GridGeometry& b) {
    EXPECT_EQ(a.dims, b.dims);
    for (int d = 0; d < 3; ++d) {
        EXPECT_EQ(a.spacingMm[d], b.spacingMm[d]) << "axis " << d;
        EXPECT_EQ(a.originMm[d], b.originMm[d]) << "axis " << d;
    }
}

void expectSameSamples(const Volume& a, const Volume& b) {
    expectSameGeometry(a.geometry(), b.geometry());
    ASSERT_EQ(a.scalarType(), b.scalarType());
    ASSERT_EQ(a.byteCount(), b.byteCount());
    EXPECT_EQ(std::memcmp(a.bytes(), b.bytes(), a.byteCount()), 0);
}

std::string slurp(const fs::path& p) {
    std::ifstream in(p, std::ios::binary);
    return std::string((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
}

class WriterTest : public sharpct_test::TempDirTest {
protected:
    WriterTest() : TempDirTest("sharpct-writer-test") {}

    std::set<std::string> listing() const {
        std::set<std::string> names;
        for (const auto& e : fs::directory_iterator(mDir)) names.insert(e.path().filename());
        return names;
    }
};

TEST_F(WriterTest, FormatFromPathAndName) {
    EXPECT_EQ(formatFromPath("a/b.nrrd"), VolumeFormat::Nrrd);
    EXPECT_EQ(formatFromPath("b.NRRD"), VolumeFormat::Nrrd);
    EXPECT_EQ(formatFromPath("b.raw"), VolumeFormat::Raw);
    EXPECT_EQ(formatFromPath("b.mha"), VolumeFormat::MetaImage);
    EXPECT_EQ(formatFromPath("b.mhd"), VolumeFormat::MetaImage);
    EXPECT_EQ(formatFromPath("b.h5"), VolumeFormat::Hdf5);
    EXPECT_EQ(formatFromPath("b.hdf5"), VolumeFormat::Hdf5);
    EXPECT_EQ(formatFromPath("b.tif"), VolumeFormat::Tiff);
    EXPECT_EQ(formatFromPath("b.tiff"), VolumeFormat::Tiff);
    EXPECT_THROW_WITH(formatFromPath("b.vgi"), ValueError, "b.vgi", "'.vgi'", ".nrrd");
    EXPECT_THROW_WITH(formatFromPath("noext"), ValueError, "noext");

    EXPECT_EQ(formatFromName("nrrd"), VolumeFormat::Nrrd);
    EXPECT_EQ(formatFromName("nrrd-gzip"), VolumeFormat::NrrdGzip);
    EXPECT_EQ(formatFromName("raw"), VolumeFormat::Raw);
    EXPECT_EQ(formatFromName("mha"), VolumeFormat::MetaImage);
    EXPECT_EQ(formatFromName("hdf5"), VolumeFormat::Hdf5);
    EXPECT_EQ(formatFromName("tiff"), VolumeFormat::Tiff);
    EXPECT_THROW_WITH(formatFromName("png"), ValueError, "'png'", "nrrd-gzip");
}

TEST_F(WriterTest, EveryWriterEveryTypeRoundTrips) {
    struct Target {
        VolumeFormat format;
        const char* name;
        const char* readFormat;
    };
    const Target targets[] = {{VolumeFormat::Nrrd, "v.nrrd", "nrrd"},
                              {VolumeFormat::NrrdGzip, "g.nrrd", "nrrd-gzip"},
                              {VolumeFormat::Raw, "v.raw", "nrrd"},  // through v.nhdr
                              {VolumeFormat::MetaImage, "v.mha", "mha"},
                              {VolumeFormat::MetaImage, "d.mhd", "mha"}};
    for (ScalarType t : kAllTypes) {
        Volume v = analytic({9, 7, 12}, t);
        v.isovalueHint = 12.25;
        v.keyValues["scanner"] = "XT-225";
        for (const Target& target : targets) {
            SCOPED_TRACE(std::string(scalarTypeName(t)) + " " + target.name);
            const std::string p = file(target.name);
            auto w = createVolumeWriter(p, infoOf(v), target.format);
            writeInSlabs(*w, v);
            auto r = openVolume(p);
            EXPECT_EQ(r->info().format, target.readFormat);
            EXPECT_EQ(r->info().type, t);
            EXPECT_EQ(r->info().isovalueHint, 12.25);
            EXPECT_EQ(r->info().keyValues.at("scanner"), "XT-225");
            expectSameSamples(readWholeVolume(*r), v);
        }
        // NRRD files are ordinary NRRD: the in-memory reader agrees, and the raw writer's
        // header describes its data file.
        expectSameSamples(readNrrd(file("v.nrrd")), v);
        expectSameSamples(readNrrd(file("g.nrrd")), v);
        expectSameSamples(readNrrd(file("v.nhdr")), v);
        EXPECT_NE(slurp(file("v.nhdr")).find("\ndata file: v.raw\n"), std::string::npos);
        EXPECT_NE(slurp(file("d.mhd")).find("\nElementDataFile = d.raw\n"), std::string::npos);
        EXPECT_EQ(slurp(file("v.mha")).rfind("ObjectType = Image\n", 0), 0u);
        EXPECT_EQ(fs::file_size(file("v.raw")), v.byteCount());
        EXPECT_EQ(fs::file_size(file("d.raw")), v.byteCount());  // the .mhd's data file
    }
}

TEST_F(WriterTest, GzipIsStreamedAndCompresses) {
    GridGeometry g;
    g.dims = {64, 64, 64};
    Volume v(g, ScalarType::UInt16);  // all zero: compresses to almost nothing
    auto w = createNrrdWriter(file("z.nrrd"), infoOf(v), true);
    writeInSlabs(*w, v);
    EXPECT_LT(fs::file_size(file("z.nrrd")), v.byteCount() / 50);
    expectSameSamples(readNrrd(file("z.nrrd")), v);
}

TEST_F(WriterTest, WriterMisuseAndBadInfo) {
    const Volume v = analytic({4, 3, 5}, ScalarType::Float32);
    const std::size_t plane = 4 * 3 * sizeof(float);
    {
        auto w = createVolumeWriter(file("a.nrrd"), infoOf(v), VolumeFormat::Nrrd);
        EXPECT_THROW_WITH(w->writeSlab(1, 2, v.bytes()), ValueError, file("a.nrrd"),
                          "out of order", "from 0");
        w->writeSlab(0, 2, v.bytes());
        EXPECT_THROW_WITH(w->writeSlab(3, 4, v.bytes()), ValueError, "expected planes from 2");
        EXPECT_THROW_WITH(w->writeSlab(2, 6, v.bytes()), ValueError, "at most 5");
        EXPECT_THROW_WITH(w->close(), ValueError, "close() after 2 of 5 planes");
        w->writeSlab(2, 5, v.bytes() + 2 * plane);
        w->close();
        w->close();  // twice is harmless
        EXPECT_THROW_WITH(w->writeSlab(5, 5, v.bytes()), ValueError, "after close()");
    }
    expectSameSamples(readNrrd(file("a.nrrd")), v);

    VolumeInfo bad = infoOf(v);
    bad.geometry.spacingMm[1] = 0.0;
    EXPECT_THROW_WITH(createVolumeWriter(file("b.nrrd"), bad, VolumeFormat::Nrrd), ValueError,
                      file("b.nrrd"), "spacing");
    bad = infoOf(v);
    bad.geometry.dims.y = 0;
    EXPECT_THROW_WITH(createVolumeWriter(file("b.mha"), bad, VolumeFormat::MetaImage),
                      ValueError, "dimensions");
    bad = infoOf(v);
    bad.isovalueHint = std::numeric_limits<double>::quiet_NaN();
    EXPECT_THROW_WITH(createVolumeWriter(file("b.raw"), bad, VolumeFormat::Raw), ValueError,
                      "isovalue");
    bad = infoOf(v);
    bad.keyValues["a:=b"] = "c";
    EXPECT_THROW_WITH(createVolumeWriter(file("b.nrrd"), bad, VolumeFormat::Nrrd), ValueError,
                      "':='");
    EXPECT_THROW_WITH(createMetaImageWriter(file("b.img"), infoOf(v)), ValueError, ".mha");
    EXPECT_THROW_WITH(createVolumeWriter((mDir / "no" / "such" / "x.nrrd").string(), infoOf(v),
                                         VolumeFormat::Nrrd),
                      IoError, "x.nrrd", "cannot create");
}

TEST_F(WriterTest, ConvertRoundTripNrrdRawMhaNrrd) {
    Volume v = analytic({11, 13, 17}, ScalarType::UInt16);
    v.isovalueHint = 1000.5;
    v.keyValues["sample"] = "bracket 7";
    writeNrrd(file("in.nrrd"), v);

    convertVolume(file("in.nrrd"), file("a.raw"), VolumeFormat::Raw);
    EXPECT_TRUE(fs::exists(file("a.nhdr")));
    convertVolume(file("a.nhdr"), file("b.mha"), VolumeFormat::MetaImage);
    convertVolume(file("b.mha"), file("c.nrrd"), formatFromPath(file("c.nrrd")));
    const Volume back = readNrrd(file("c.nrrd"));
    expectSameSamples(back, v);
    EXPECT_EQ(back.isovalueHint, v.isovalueHint);
    // Keys survive; "isovalue" is the hint itself and comes back as such.
    EXPECT_EQ(back.keyValues, readNrrd(file("in.nrrd")).keyValues);
    EXPECT_EQ(back.keyValues.at("sample"), "bracket 7");

    // The same through gzip NRRD and a detached MetaImage, and from the raw file by options.
    convertVolume(file("c.nrrd"), file("d.nrrd"), VolumeFormat::NrrdGzip);
    convertVolume(file("d.nrrd"), file("e.mhd"), VolumeFormat::MetaImage);
    RawOptions raw;
    raw.dims = v.dims();
    raw.type = v.scalarType();
    raw.spacingMm = v.geometry().spacingMm;
    raw.originMm = v.geometry().originMm;
    convertVolume(file("e.raw"), file("f.nrrd"), VolumeFormat::Nrrd, raw);
    expectSameSamples(readNrrd(file("f.nrrd")), v);
    auto r = openVolume(file("e.mhd"));
    expectSameSamples(readWholeVolume(*r), v);

    // Nothing is left behind but the outputs.
    const std::set<std::string> expected = {"in.nrrd", "a.raw", "a.nhdr", "b.mha", "c.nrrd",
                                            "d.nrrd",  "e.mhd", "e.raw",  "f.nrrd"};
    EXPECT_EQ(listing(), expected);
}

TEST_F(WriterTest, ConvertSharedTestDataAndManySlabs) {
    SHARPCT_REQUIRE_SHARED_DATA();
    const fs::path in = kTestData / "cube3D.A10x.nrrd";
    convertVolume(in.string(), file("cube.mha"), VolumeFormat::MetaImage);
    auto r = openVolume(file("cube.mha"));
    expectSameSamples(readWholeVolume(*r), readNrrd(in));

    // Planes of 16 MiB: the 64 MiB slab bound makes this a slab of 4 planes and one of 1.
    GridGeometry g;
    g.dims = {4096, 4096, 5};
    Volume big(g, ScalarType::UInt8);
    for (Index z = 0; z < g.dims.z; ++z)
        std::memset(big.bytes() + static_cast<std::size_t>(z) * 4096 * 4096,
                    static_cast<int>(z * 40 + 1), 4096 * 4096);
    writeNrrd(file("big.nrrd"), big);
    convertVolume(file("big.nrrd"), file("big.raw"), VolumeFormat::Raw);
    expectSameSamples(readNrrd(file("big.nhdr")), big);
}

TEST_F(WriterTest, ConvertFailuresLeaveNothingBehind) {
    Volume v = analytic({5, 4, 30}, ScalarType::Float32);
    v.setValueAt({1, 2, 25}, std::numeric_limits<double>::quiet_NaN());
    writeNrrd(file("nan.nrrd"), v);
    const std::set<std::string> before = listing();
    EXPECT_THROW_WITH(convertVolume(file("nan.nrrd"), file("out.mhd"), VolumeFormat::MetaImage),
                      FormatError, file("nan.nrrd"), "voxel (1,2,25)", "NaN");
    EXPECT_EQ(listing(), before);

    EXPECT_THROW_WITH(convertVolume(file("none.nrrd"), file("out.nrrd"), VolumeFormat::Nrrd),
                      IoError, file("none.nrrd"), "no such file");
    writeNrrd(file("ok.nrrd"), analytic({3, 3, 3}, ScalarType::UInt8));
    EXPECT_THROW_WITH(convertVolume(file("ok.nrrd"), (mDir / "nodir" / "o.nrrd").string(),
                                    VolumeFormat::Nrrd),
                      IoError, "o.nrrd", "does not exist");
    EXPECT_EQ(listing(), (std::set<std::string>{"nan.nrrd", "ok.nrrd"}));
}

// HDF5 and TIFF come from their own files (hdf5_volume.cpp, tiff_stack.cpp); here only that
// the dispatch reaches them and convertVolume carries the samples through.
TEST_F(WriterTest, ConvertThroughHdf5AndTiff) {
    Volume v = analytic({10, 8, 6}, ScalarType::UInt16);
    writeNrrd(file("in.nrrd"), v);

    convertVolume(file("in.nrrd"), file("v.h5"), formatFromPath(file("v.h5")));
    for (const std::string& spec : {file("v.h5"), file("v.h5") + ":/volume"}) {
        SCOPED_TRACE(spec);
        auto r = openVolume(spec);
        EXPECT_EQ(r->info().format, "hdf5");
        expectSameSamples(readWholeVolume(*r), v);
    }
    convertVolume(file("v.h5"), file("back.nrrd"), VolumeFormat::Nrrd);
    expectSameSamples(readNrrd(file("back.nrrd")), v);

    convertVolume(file("in.nrrd"), file("v.tif"), formatFromName("tiff"));
    auto t = openVolume(file("v.tif"));
    EXPECT_EQ(t->info().format, "tiff");
    EXPECT_EQ(t->info().type, v.scalarType());
    EXPECT_EQ(t->info().geometry.dims, v.dims());
    const Volume fromTiff = readWholeVolume(*t);
    ASSERT_EQ(fromTiff.byteCount(), v.byteCount());
    EXPECT_EQ(std::memcmp(fromTiff.bytes(), v.bytes(), v.byteCount()), 0);
}

}  // namespace
