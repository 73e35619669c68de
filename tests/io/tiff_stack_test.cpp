// Tests of the TIFF stack reader and writer (src/io/tiff_stack.cpp, declared in
// io/formats.hpp): round trips through the writer (folder, name pattern, multi-page file),
// slices made by hand with libtiff (strips and tiles, big-endian, deflate/LZW with predictors,
// signed and float samples), natural ordering of slice names, the z-slab access pattern of
// the streaming engine, and every kind of bad input.

#include "sharpct/error.hpp"
#include "sharpct/io/formats.hpp"

#include "support/reader_patterns.hpp"
#include "support/temp_dir.hpp"

#include <gtest/gtest.h>
#include <tiffio.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <limits>
#include <optional>
#include <random>
#include <string>
#include <vector>

namespace fs = std::filesystem;
using sharpct::Box;
using sharpct::FormatError;
using sharpct::Index;
using sharpct::Index3;
using sharpct::IoError;
using sharpct::ScalarType;
using sharpct::ValueError;
using sharpct::io::createTiffWriter;
using sharpct::io::openTiffStack;
using sharpct::io::VolumeInfo;
using sharpct::io::VolumeReader;

namespace {

class TiffStackTest : public sharpct_test::TempDirTest {
protected:
    TiffStackTest() : TempDirTest("sharpct-tiff-stack") {}
};

using sharpct_test::boxText;
using sharpct_test::expectBox;
using sharpct_test::field;
using sharpct_test::sampleValue;

// Plane z of field<T> over a width x height slice.
template <class T>
std::vector<T> plane(Index width, Index height, Index z) {
    return field<T>(Box{{0, 0, z}, {width, height, z + 1}});
}

template <class T>
void expectAllPatterns(VolumeReader& r) {
    sharpct_test::expectAllPatterns<T>(r, 4321);
}

// ---- Writing slices by hand with libtiff ----------------------------------------------------

struct SliceSpec {
    std::uint32_t width = 37, height = 29;
    int bits = 8;
    int format = SAMPLEFORMAT_UINT;
    int samples = 1;
    int photometric = PHOTOMETRIC_MINISBLACK;
    bool tiled = false;
    std::uint32_t tileWidth = 16, tileHeight = 16;
    std::uint32_t rowsPerStrip = 3;
    int compression = COMPRESSION_NONE;
    int predictor = 0;  // 0: none set
    bool bigEndian = false;
    std::optional<int> resolutionUnit;
    float xResolution = 0, yResolution = 0;
    std::string description;  // ImageDescription, when not empty
};

// Writes one slice; `data` holds height rows of TIFFScanlineSize bytes (x fastest).
void writeSlice(const std::string& path, const SliceSpec& s, const void* data) {
    TIFF* tif = TIFFOpen(path.c_str(), s.bigEndian ? "wb" : "wl");
    ASSERT_NE(tif, nullptr) << path;
    TIFFSetField(tif, TIFFTAG_IMAGEWIDTH, s.width);
    TIFFSetField(tif, TIFFTAG_IMAGELENGTH, s.height);
    TIFFSetField(tif, TIFFTAG_BITSPERSAMPLE, s.bits);
    TIFFSetField(tif, TIFFTAG_SAMPLESPERPIXEL, s.samples);
    TIFFSetField(tif, TIFFTAG_SAMPLEFORMAT, s.format);
    TIFFSetField(tif, TIFFTAG_PHOTOMETRIC, s.photometric);
    TIFFSetField(tif, TIFFTAG_PLANARCONFIG, PLANARCONFIG_CONTIG);
    TIFFSetField(tif, TIFFTAG_COMPRESSION, s.compression);
    if (s.predictor) TIFFSetField(tif, TIFFTAG_PREDICTOR, s.predictor);
    if (s.resolutionUnit) {
        TIFFSetField(tif, TIFFTAG_RESOLUTIONUNIT, *s.resolutionUnit);
        TIFFSetField(tif, TIFFTAG_XRESOLUTION, double(s.xResolution));
        TIFFSetField(tif, TIFFTAG_YRESOLUTION, double(s.yResolution));
    }
    if (!s.description.empty()) TIFFSetField(tif, TIFFTAG_IMAGEDESCRIPTION, s.description.c_str());
    const auto* bytes = static_cast<const std::uint8_t*>(data);
    const auto line = static_cast<std::size_t>(TIFFScanlineSize64(tif));
    if (s.tiled) {
        TIFFSetField(tif, TIFFTAG_TILEWIDTH, s.tileWidth);
        TIFFSetField(tif, TIFFTAG_TILELENGTH, s.tileHeight);
        const std::size_t pixel = static_cast<std::size_t>(s.samples * s.bits / 8);
        std::vector<std::uint8_t> tile(static_cast<std::size_t>(TIFFTileSize64(tif)));
        for (std::uint32_t ty = 0; ty < s.height; ty += s.tileHeight)
            for (std::uint32_t tx = 0; tx < s.width; tx += s.tileWidth) {
                std::fill(tile.begin(), tile.end(), 0);  // padding beyond the image edge
                for (std::uint32_t y = ty; y < std::min(s.height, ty + s.tileHeight); ++y) {
                    const std::uint32_t n = std::min(s.width, tx + s.tileWidth) - tx;
                    std::memcpy(&tile[(y - ty) * s.tileWidth * pixel],
                                bytes + y * line + tx * pixel, n * pixel);
                }
                ASSERT_GE(TIFFWriteEncodedTile(tif, TIFFComputeTile(tif, tx, ty, 0, 0), tile.data(),
                                               static_cast<tmsize_t>(tile.size())),
                          0);
            }
    } else {
        TIFFSetField(tif, TIFFTAG_ROWSPERSTRIP, s.rowsPerStrip);
        for (std::uint32_t y = 0, strip = 0; y < s.height; y += s.rowsPerStrip, ++strip) {
            const std::uint32_t rows = std::min(s.rowsPerStrip, s.height - y);
            std::vector<std::uint8_t> buf(bytes + y * line, bytes + (y + rows) * line);
            ASSERT_GE(
                TIFFWriteEncodedStrip(tif, strip, buf.data(), static_cast<tmsize_t>(buf.size())),
                0);
        }
    }
    TIFFClose(tif);
}

template <class T>
SliceSpec specFor(SliceSpec s = {}) {
    s.bits = 8 * sizeof(T);
    s.format = std::is_floating_point_v<T> ? SAMPLEFORMAT_IEEEFP
               : std::is_signed_v<T>       ? SAMPLEFORMAT_INT
                                           : SAMPLEFORMAT_UINT;
    return s;
}

// Writes slice z of field<T> to `path`.
template <class T>
void writeFieldSlice(const std::string& path, const SliceSpec& s, Index z) {
    const auto v = plane<T>(s.width, s.height, z);
    writeSlice(path, specFor<T>(s), v.data());
}

std::string readBytes(const std::string& p) {
    std::ifstream in(p, std::ios::binary);
    return {std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
}

// Runs f, expecting an exception E whose message holds every one of `parts`.
template <class E, class F>
void expectThrows(F&& f, const std::vector<std::string>& parts) {
    try {
        f();
        ADD_FAILURE() << "no exception thrown";
    } catch (const E& e) {
        const std::string msg = e.what();
        for (const std::string& p : parts)
            EXPECT_NE(msg.find(p), std::string::npos) << "'" << p << "' not in: " << msg;
    } catch (const std::exception& e) {
        ADD_FAILURE() << "wrong exception type: " << e.what();
    }
}

// Opens quietly: the reader always warns that TIFF has no z spacing.
std::unique_ptr<VolumeReader> openQuietly(const std::string& spec) {
    ::testing::internal::CaptureStderr();
    try {
        auto r = openTiffStack(spec);
        ::testing::internal::GetCapturedStderr();
        return r;
    } catch (...) {
        ::testing::internal::GetCapturedStderr();
        throw;
    }
}

VolumeInfo makeInfo(const Index3& dims, ScalarType type) {
    VolumeInfo info;
    info.geometry.dims = dims;
    info.geometry.spacingMm = {0.5, 0.25, 1.5};
    info.type = type;
    return info;
}

// Writes field<T> through the writer in slabs of uneven thickness.
template <class T>
void writeField(const std::string& path, const VolumeInfo& info) {
    auto w = createTiffWriter(path, info);
    sharpct_test::writeFieldInSlabs<T>(*w, info.geometry.dims);
}

// ---- Round trips through the writer, every sample type ----------------------------------

template <class T>
class TiffRoundTrip : public TiffStackTest {};
TYPED_TEST_SUITE(TiffRoundTrip, sharpct_test::AllSampleTypes);

TYPED_TEST(TiffRoundTrip, FolderReadsBackExactly) {
    using T = TypeParam;
    const VolumeInfo info = makeInfo({37, 29, 23}, sharpct::scalarTypeOf<T>());
    const std::string dir = this->file("out");
    writeField<T>(dir, info);
    EXPECT_TRUE(fs::exists(dir + "/slice_0000.tif"));
    EXPECT_TRUE(fs::exists(dir + "/slice_0022.tif"));

    auto r = openQuietly(dir);
    EXPECT_EQ(r->info().geometry.dims, info.geometry.dims);
    EXPECT_EQ(r->info().type, info.type);
    EXPECT_EQ(r->info().format, "tiff");
    EXPECT_EQ(r->info().sourcePath, dir);
    // The spacing travels exactly in the description.
    EXPECT_EQ(r->info().geometry.spacingMm, (sharpct::Vec3d{0.5, 0.25, 1.5}));
    expectAllPatterns<T>(*r);
}

TYPED_TEST(TiffRoundTrip, MultiPageFileReadsBackExactly) {
    using T = TypeParam;
    const VolumeInfo info = makeInfo({37, 29, 11}, sharpct::scalarTypeOf<T>());
    const std::string path = this->file("sub/stack.tif");
    writeField<T>(path, info);
    ASSERT_TRUE(fs::is_regular_file(path));
    auto r = openQuietly(path);
    EXPECT_EQ(r->info().geometry.dims, info.geometry.dims);
    EXPECT_EQ(r->info().type, info.type);
    expectAllPatterns<T>(*r);
}

TEST_F(TiffStackTest, PatternNamesTheSlices) {
    const VolumeInfo info = makeInfo({1100, 61, 9}, ScalarType::UInt16);  // 3 strips a slice
    writeField<std::uint16_t>(file("out/img_%03d.tif"), info);
    EXPECT_TRUE(fs::exists(file("out/img_000.tif")));
    EXPECT_TRUE(fs::exists(file("out/img_008.tif")));
    EXPECT_FALSE(fs::exists(file("out/img_009.tif")));
    auto r = openQuietly(file("out/img_*.tif"));
    EXPECT_EQ(r->info().geometry.dims, info.geometry.dims);
    expectAllPatterns<std::uint16_t>(*r);
    EXPECT_GT(r->bytesRead(), 0u);
    // Uncompressed: a whole-volume read reads every strip once, i.e. the sample bytes.
    auto fresh = openQuietly(file("out"));
    expectBox<std::uint16_t>(*fresh, fresh->info().geometry.vertexBox());
    EXPECT_EQ(fresh->bytesRead(), 1100u * 61 * 9 * 2);
}

TEST_F(TiffStackTest, WriterIsDeterministic) {
    const VolumeInfo info = makeInfo({37, 29, 5}, ScalarType::Float32);
    writeField<float>(file("a"), info);
    writeField<float>(file("b"), info);
    writeField<float>(file("a.tif"), info);
    writeField<float>(file("b.tif"), info);
    for (int z = 0; z < 5; ++z) {
        const std::string name = "/slice_000" + std::to_string(z) + ".tif";
        const std::string a = readBytes(file("a") + name);
        EXPECT_FALSE(a.empty());
        EXPECT_TRUE(a == readBytes(file("b") + name)) << name;
    }
    EXPECT_TRUE(readBytes(file("a.tif")) == readBytes(file("b.tif")));
}

TEST_F(TiffStackTest, GeometryAndIsovalueSurviveTheWriter) {
    for (const char* out : {"out", "out.tif"}) {
        SCOPED_TRACE(out);
        VolumeInfo info = makeInfo({8, 6, 3}, ScalarType::UInt8);
        info.geometry.spacingMm = {0.123, 0.0456, 7.0};
        info.geometry.originMm = {-1.5, 2.25, 1e-3};
        info.geometry.directions = {{{0, 0, 1}, {0, -1, 0}, {1, 0, 0}}};
        info.isovalueHint = 99.5;
        writeField<std::uint8_t>(file(out), info);
        ::testing::internal::CaptureStderr();
        auto r = openTiffStack(file(out));
        EXPECT_EQ(::testing::internal::GetCapturedStderr(), "");
        EXPECT_EQ(r->info().geometry.spacingMm, info.geometry.spacingMm);
        EXPECT_EQ(r->info().geometry.originMm, info.geometry.originMm);
        EXPECT_EQ(r->info().geometry.directions, info.geometry.directions);
        EXPECT_EQ(r->info().isovalueHint, 99.5);
    }
}

TEST_F(TiffStackTest, SpacingFromImageJAndResolutionTags) {
    // What ImageJ writes: pixels per unit without a TIFF unit, the unit and z spacing and
    // the origin (in pixels) in the description.
    SliceSpec ij;
    ij.resolutionUnit = RESUNIT_NONE;
    ij.xResolution = ij.yResolution = 0.5f;  // 2 um pixels
    ij.description = "ImageJ=1.54f\nimages=2\nslices=2\nunit=micron\nspacing=4.0\n"
                     "xorigin=10\nloop=false\n";
    fs::create_directories(file("ij"));
    writeFieldSlice<std::uint8_t>(file("ij/a0.tif"), ij, 0);
    writeFieldSlice<std::uint8_t>(file("ij/a1.tif"), ij, 1);
    ::testing::internal::CaptureStderr();
    auto j = openTiffStack(file("ij"));
    EXPECT_EQ(::testing::internal::GetCapturedStderr(), "");
    EXPECT_NEAR(j->info().geometry.spacingMm[0], 0.002, 1e-15);
    EXPECT_NEAR(j->info().geometry.spacingMm[1], 0.002, 1e-15);
    EXPECT_NEAR(j->info().geometry.spacingMm[2], 0.004, 1e-15);
    EXPECT_NEAR(j->info().geometry.originMm[0], -0.02, 1e-15);
    // ImageJ's unit= without z spacing: x, y known, z 1 mm with the warning.
    ij.description = "ImageJ=1.54f\nunit=um\n";
    fs::create_directories(file("ij2"));
    writeFieldSlice<std::uint8_t>(file("ij2/a0.tif"), ij, 0);
    ::testing::internal::CaptureStderr();
    auto j2 = openTiffStack(file("ij2"));
    const std::string err2 = ::testing::internal::GetCapturedStderr();
    EXPECT_NEAR(j2->info().geometry.spacingMm[0], 0.002, 1e-15);
    EXPECT_EQ(j2->info().geometry.spacingMm[2], 1.0);
    EXPECT_NE(err2.find("no z spacing"), std::string::npos) << err2;
    // A sharpct key that is not numbers is an error naming the slice.
    ij.description = "sharpct.spacing=1,2\n";
    fs::create_directories(file("bad"));
    writeFieldSlice<std::uint8_t>(file("bad/a0.tif"), ij, 0);
    expectThrows<FormatError>([&] { openTiffStack(file("bad")); }, {"a0.tif", "sharpct.spacing"});

    // Resolution tags in centimetres without a description: x, y from them, z missing.
    SliceSpec cm;
    cm.resolutionUnit = RESUNIT_CENTIMETER;
    cm.xResolution = 10.0f / 0.123f;
    cm.yResolution = 10.0f / 0.0456f;
    fs::create_directories(file("out"));
    writeFieldSlice<std::uint8_t>(file("out/a.tif"), cm, 0);
    ::testing::internal::CaptureStderr();
    auto r = openTiffStack(file("out"));
    const std::string err = ::testing::internal::GetCapturedStderr();
    // libtiff keeps resolutions as floats.
    EXPECT_NEAR(r->info().geometry.spacingMm[0], 0.123, 0.123 * 1e-6);
    EXPECT_NEAR(r->info().geometry.spacingMm[1], 0.0456, 0.0456 * 1e-6);
    EXPECT_EQ(r->info().geometry.spacingMm[2], 1.0);
    EXPECT_NE(err.find("warning"), std::string::npos) << err;
    EXPECT_NE(err.find(file("out")), std::string::npos) << err;
    EXPECT_NE(err.find("--spacing"), std::string::npos) << err;

    // Inches (the TIFF default, usually a meaningless 72 dpi) are ignored.
    SliceSpec s;
    s.resolutionUnit = RESUNIT_INCH;
    s.xResolution = s.yResolution = 300;
    fs::create_directories(file("inch"));
    writeFieldSlice<std::uint8_t>(file("inch/a.tif"), s, 0);
    EXPECT_EQ(openQuietly(file("inch"))->info().geometry.spacingMm,
              (sharpct::Vec3d{1.0, 1.0, 1.0}));
}

// ---- Slices written by hand -------------------------------------------------------------

TEST_F(TiffStackTest, NaturalOrderOfSliceNames) {
    // s1 ... s13 hold planes z = 0 ... 12; plain string order would put s10 before s2.
    const std::string dir = file("stack");
    fs::create_directories(dir);
    for (int n = 1; n <= 13; ++n)
        writeFieldSlice<std::uint8_t>(dir + "/s" + std::to_string(n) + (n == 13 ? ".TIF" : ".tif"),
                                      {}, n - 1);
    std::ofstream(dir + "/notes.txt") << "not a slice\n";
    std::ofstream(dir + "/._s1.tif") << "macOS resource fork, not a slice\n";
    fs::create_directories(dir + "/folder.tif");
    auto r = openQuietly(dir);
    EXPECT_EQ(r->info().geometry.dims, (Index3{37, 29, 13}));
    expectAllPatterns<std::uint8_t>(*r);

    // Glob matches are ordered the same way (and glob is case-sensitive: no s13.TIF).
    auto g = openQuietly(dir + "/s*.tif");
    EXPECT_EQ(g->info().geometry.dims, (Index3{37, 29, 12}));
    expectAllPatterns<std::uint8_t>(*g);

    // Zero padding does not change the order.
    const std::string padded = file("padded");
    fs::create_directories(padded);
    writeFieldSlice<std::uint8_t>(padded + "/img_0010.tif", {}, 2);
    writeFieldSlice<std::uint8_t>(padded + "/img_9.tif", {}, 1);
    writeFieldSlice<std::uint8_t>(padded + "/img_02.tif", {}, 0);
    expectAllPatterns<std::uint8_t>(*openQuietly(padded));
}

TEST_F(TiffStackTest, BigEndianStrips) {
    const std::string dir = file("be");
    fs::create_directories(dir);
    SliceSpec s;
    s.bigEndian = true;
    s.rowsPerStrip = 3;  // 29 rows: a short last strip
    for (int z = 0; z < 9; ++z)
        writeFieldSlice<std::uint16_t>(dir + "/z" + std::to_string(z) + ".tif", s, z);
    auto r = openQuietly(dir);
    EXPECT_EQ(r->info().type, ScalarType::UInt16);
    expectAllPatterns<std::uint16_t>(*r);
}

TEST_F(TiffStackTest, SignedTilesWithDeflateAndPredictor) {
    if (!TIFFIsCODECConfigured(COMPRESSION_ADOBE_DEFLATE)) GTEST_SKIP() << "no deflate codec";
    const std::string dir = file("tiles");
    fs::create_directories(dir);
    SliceSpec s;
    s.tiled = true;  // 16 x 16 tiles over 37 x 29: partial tiles at both edges
    s.compression = COMPRESSION_ADOBE_DEFLATE;
    s.predictor = PREDICTOR_HORIZONTAL;
    for (int z = 0; z < 10; ++z)
        writeFieldSlice<std::int16_t>(dir + "/z" + std::to_string(z) + ".tiff", s, z);
    auto r = openQuietly(dir);
    EXPECT_EQ(r->info().type, ScalarType::Int16);
    expectAllPatterns<std::int16_t>(*r);
    // Compressed formats count compressed bytes.
    EXPECT_GT(r->bytesRead(), 0u);
}

TEST_F(TiffStackTest, FloatStripsWithFloatingPointPredictor) {
    if (!TIFFIsCODECConfigured(COMPRESSION_ADOBE_DEFLATE)) GTEST_SKIP() << "no deflate codec";
    const std::string dir = file("float");
    fs::create_directories(dir);
    SliceSpec s;
    s.compression = COMPRESSION_ADOBE_DEFLATE;
    s.predictor = PREDICTOR_FLOATINGPOINT;
    s.rowsPerStrip = 4;
    for (int z = 0; z < 8; ++z)
        writeFieldSlice<float>(dir + "/z" + std::to_string(z) + ".tif", s, z);
    auto r = openQuietly(dir);
    EXPECT_EQ(r->info().type, ScalarType::Float32);
    expectAllPatterns<float>(*r);
}

TEST_F(TiffStackTest, SlicesMayDifferInLayoutAndCompression) {
    if (!TIFFIsCODECConfigured(COMPRESSION_LZW)) GTEST_SKIP() << "no LZW codec";
    const std::string dir = file("mixed");
    fs::create_directories(dir);
    for (int z = 0; z < 8; ++z) {
        SliceSpec s;
        s.tiled = z % 2 == 1;
        s.tileWidth = 32;
        s.tileHeight = 16;
        s.compression = z % 3 == 0 ? COMPRESSION_LZW : COMPRESSION_NONE;
        s.bigEndian = z % 4 == 0;
        s.rowsPerStrip = static_cast<std::uint32_t>(1 + z);
        writeFieldSlice<std::uint8_t>(dir + "/z" + std::to_string(z) + ".tif", s, z);
    }
    expectAllPatterns<std::uint8_t>(*openQuietly(dir));
}

// ---- Bad input --------------------------------------------------------------------------

TEST_F(TiffStackTest, MissingFolder) {
    const std::string dir = file("absent");
    expectThrows<IoError>([&] { openTiffStack(dir); }, {dir, "no such folder"});
}

TEST_F(TiffStackTest, EmptyFolderAndNoMatches) {
    const std::string dir = file("empty");
    fs::create_directories(dir);
    std::ofstream(dir + "/readme.txt") << "no slices here\n";
    expectThrows<FormatError>([&] { openTiffStack(dir); }, {dir, "no .tif or .tiff files"});
    expectThrows<FormatError>([&] { openTiffStack(dir + "/*.tif"); },
                              {dir + "/*.tif", "no files match"});
}

TEST_F(TiffStackTest, SliceOfTheWrongSize) {
    const std::string dir = file("stack");
    fs::create_directories(dir);
    writeFieldSlice<std::uint8_t>(dir + "/s1.tif", {}, 0);
    writeFieldSlice<std::uint8_t>(dir + "/s2.tif", {}, 1);
    SliceSpec narrow;
    narrow.width = 36;
    writeFieldSlice<std::uint8_t>(dir + "/s3.tif", narrow, 2);
    auto r = openQuietly(dir);  // slices are checked when read
    expectBox<std::uint8_t>(*r, Box{{0, 0, 0}, {37, 29, 2}});
    std::vector<std::uint8_t> out(37 * 29 * 3);
    expectThrows<FormatError>(
        [&] {
            r->readBox(Box{{0, 0, 0}, {37, 29, 3}}, out.data());
        },
        {dir + "/s3.tif", "36x29", "expected 37x29", dir + "/s1.tif"});
}

TEST_F(TiffStackTest, SliceOfTheWrongType) {
    const std::string dir = file("stack");
    fs::create_directories(dir);
    writeFieldSlice<std::uint8_t>(dir + "/s1.tif", {}, 0);
    writeFieldSlice<std::uint16_t>(dir + "/s2.tif", {}, 1);
    auto r = openQuietly(dir);
    std::vector<std::uint8_t> out(37 * 29 * 2);
    expectThrows<FormatError>(
        [&] {
            r->readBox(Box{{0, 0, 0}, {37, 29, 2}}, out.data());
        },
        {dir + "/s2.tif", "uint16", "expected uint8"});
}

TEST_F(TiffStackTest, RgbSlice) {
    const std::string dir = file("rgb");
    fs::create_directories(dir);
    SliceSpec s;
    s.samples = 3;
    s.photometric = PHOTOMETRIC_RGB;
    const std::vector<std::uint8_t> rgb(37 * 29 * 3, 100);
    writeSlice(dir + "/a.tif", s, rgb.data());
    expectThrows<FormatError>([&] { openQuietly(dir); },
                              {dir + "/a.tif", "3 samples per pixel", "expected 1"});
}

TEST_F(TiffStackTest, UnsupportedBitDepth) {
    const std::string dir = file("bilevel");
    fs::create_directories(dir);
    SliceSpec s;
    s.bits = 1;
    s.rowsPerStrip = 29;
    const std::vector<std::uint8_t> bits((37 + 7) / 8 * 29, 0x55);
    writeSlice(dir + "/a.tif", s, bits.data());
    expectThrows<FormatError>([&] { openQuietly(dir); },
                              {dir + "/a.tif", "1 bits per sample", "unsupported"});
    SliceSpec wide = specFor<std::uint16_t>();
    wide.bits = 12;
    fs::create_directories(file("twelve"));
    const std::vector<std::uint8_t> packed(37 * 29 * 2, 0);
    writeSlice(file("twelve/a.tif"), wide, packed.data());
    expectThrows<FormatError>([&] { openQuietly(file("twelve")); },
                              {file("twelve/a.tif"), "12 bits per sample"});
}

TEST_F(TiffStackTest, CorruptFiles) {
    const std::string dir = file("corrupt");
    fs::create_directories(dir);
    std::ofstream(dir + "/s1.tif", std::ios::binary) << std::string(1000, '\x5a');
    expectThrows<FormatError>([&] { openQuietly(dir); },
                              {dir + "/s1.tif", "not a readable TIFF file"});

    // A good first slice, then a bad one: found when that slice is read.
    const std::string later = file("later");
    fs::create_directories(later);
    writeFieldSlice<std::uint8_t>(later + "/s1.tif", {}, 0);
    std::ofstream(later + "/s2.tif", std::ios::binary) << "II*\0garbage";
    auto r = openQuietly(later);
    std::vector<std::uint8_t> out(37 * 29 * 2);
    expectThrows<FormatError>(
        [&] {
            r->readBox(Box{{0, 0, 0}, {37, 29, 2}}, out.data());
        },
        {later + "/s2.tif"});
}

TEST_F(TiffStackTest, CorruptCompressedData) {
    if (!TIFFIsCODECConfigured(COMPRESSION_ADOBE_DEFLATE)) GTEST_SKIP() << "no deflate codec";
    const std::string dir = file("bad");
    fs::create_directories(dir);
    SliceSpec s;
    s.compression = COMPRESSION_ADOBE_DEFLATE;
    s.rowsPerStrip = 29;
    writeFieldSlice<std::uint8_t>(dir + "/s1.tif", s, 0);
    {
        // libtiff writes the strip right after the 8-byte header and the directory after it.
        std::fstream f(dir + "/s1.tif", std::ios::in | std::ios::out | std::ios::binary);
        f.seekp(8);
        const std::string junk(64, '\xff');
        f.write(junk.data(), static_cast<std::streamsize>(junk.size()));
    }
    auto r = openQuietly(dir);
    std::vector<std::uint8_t> out(37 * 29);
    expectThrows<FormatError>(
        [&] {
            r->readBox(Box{{0, 0, 0}, {37, 29, 1}}, out.data());
        },
        {dir + "/s1.tif", "strip 0", "corrupt"});
}

TEST_F(TiffStackTest, NonFiniteSamplesNameTheSlice) {
    const std::string dir = file("nan");
    fs::create_directories(dir);
    writeFieldSlice<float>(dir + "/s1.tif", {}, 0);
    auto v = plane<float>(37, 29, 1);
    v[100] = std::numeric_limits<float>::infinity();
    writeSlice(dir + "/s2.tif", specFor<float>(), v.data());
    auto r = openQuietly(dir);
    expectBox<float>(*r, Box{{0, 0, 0}, {37, 29, 1}});
    std::vector<float> out(37 * 29 * 2);
    expectThrows<FormatError>(
        [&] {
            r->readBox(Box{{0, 0, 0}, {37, 29, 2}}, out.data());
        },
        {dir + "/s2.tif"});
}

TEST_F(TiffStackTest, BoxOutsideTheGrid) {
    writeField<std::uint8_t>(file("out"), makeInfo({4, 3, 2}, ScalarType::UInt8));
    auto r = openQuietly(file("out"));
    std::vector<std::uint8_t> out(100);
    expectThrows<ValueError>(
        [&] {
            r->readBox(Box{{0, 0, 0}, {4, 3, 3}}, out.data());
        },
        {file("out"), "outside the grid"});
}

TEST_F(TiffStackTest, WriterRejectsMisuse) {
    const VolumeInfo info = makeInfo({4, 3, 5}, ScalarType::UInt8);
    const std::vector<std::uint8_t> data(4 * 3 * 5, 1);
    expectThrows<ValueError>([&] { createTiffWriter(file("x_%s.tif"), info); },
                             {"x_%s.tif", "unsupported conversion"});
    expectThrows<ValueError>([&] { createTiffWriter(file("x_%d_%d.tif"), info); },
                             {"x_%d_%d.tif", "more than one"});
    // A '%' in a folder name is a plain character; only the file name is a pattern.
    writeField<std::uint8_t>(file("100%_%d/s_%02d.tif"), info);
    EXPECT_TRUE(fs::exists(file("100%_%d/s_04.tif")));
    expectAllPatterns<std::uint8_t>(*openQuietly(file("100%_%d")));
    {
        auto w = createTiffWriter(file("out"), info);
        expectThrows<ValueError>([&] { w->writeSlab(1, 2, data.data()); },
                                 {file("out"), "out of order"});
        w->writeSlab(0, 2, data.data());
        expectThrows<ValueError>([&] { w->close(); }, {file("out"), "2 of 5", "incomplete"});
    }
    // A folder holding other slices would mix them into this stack when read.
    fs::create_directories(file("used"));
    writeFieldSlice<std::uint8_t>(file("used/old_scan_17.tif"), {}, 0);
    expectThrows<IoError>([&] { createTiffWriter(file("used"), info); },
                          {file("used"), "old_scan_17.tif"});
    // Rewriting a stack of the same size into its own folder is fine.
    writeField<std::uint8_t>(file("out"), info);
    writeField<std::uint8_t>(file("out"), info);
}

}  // namespace
