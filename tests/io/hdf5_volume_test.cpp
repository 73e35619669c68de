// Tests of the HDF5 volume reader and writer (src/io/hdf5_volume.cpp, declared in
// io/formats.hpp): round trips through the writer, files made by hand with the HDF5 C API
// (contiguous and chunked layouts, big-endian and compressed data, attributes in the
// conventions of other tools), the z-slab access pattern of the streaming engine, and every
// kind of bad input.

#include "sharpct/error.hpp"
#include "sharpct/io/formats.hpp"

#include "support/reader_patterns.hpp"
#include "support/temp_dir.hpp"

#include <gtest/gtest.h>

// The library links HDF5 privately; its headers are under hdf5/serial on Debian.
#if __has_include(<hdf5.h>)
#include <hdf5.h>
#else
#include <hdf5/serial/hdf5.h>
#endif

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <limits>
#include <map>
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
using sharpct::io::createHdf5Writer;
using sharpct::io::openHdf5Volume;
using sharpct::io::VolumeInfo;
using sharpct::io::VolumeReader;

namespace {

class Hdf5VolumeTest : public sharpct_test::TempDirTest {
protected:
    Hdf5VolumeTest() : TempDirTest("sharpct-hdf5-volume") {}
    void SetUp() override {
        H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr);
        TempDirTest::SetUp();
    }
};

using sharpct_test::boxText;
using sharpct_test::expectBox;
using sharpct_test::field;
using sharpct_test::sampleValue;

template <class T>
void expectAllPatterns(VolumeReader& r) {
    sharpct_test::expectAllPatterns<T>(r, 12345);
}

// ---- Writing files by hand with the HDF5 C API ------------------------------------------

struct H5 {
    hid_t id;
    herr_t (*closer)(hid_t);
    ~H5() {
        if (id >= 0) closer(id);
    }
    operator hid_t() const { return id; }
};

hid_t createFile(const std::string& path) {
    const hid_t f = H5Fcreate(path.c_str(), H5F_ACC_TRUNC, H5P_DEFAULT, H5P_DEFAULT);
    EXPECT_GE(f, 0) << path;
    return f;
}

struct DatasetOptions {
    std::vector<hsize_t> chunk;  // empty: contiguous
    bool deflate = false;
};

// Writes `data` (memType, C order) as dataset `name` of shape `shape`, creating the groups on
// the way.
void writeDataset(hid_t loc, const std::string& name, hid_t fileType, hid_t memType,
                  const std::vector<hsize_t>& shape, const void* data,
                  const DatasetOptions& options = {}) {
    H5 space{H5Screate_simple(static_cast<int>(shape.size()), shape.data(), nullptr), H5Sclose};
    H5 lcpl{H5Pcreate(H5P_LINK_CREATE), H5Pclose};
    H5Pset_create_intermediate_group(lcpl, 1);
    H5 dcpl{H5Pcreate(H5P_DATASET_CREATE), H5Pclose};
    if (!options.chunk.empty()) {
        ASSERT_GE(H5Pset_chunk(dcpl, static_cast<int>(options.chunk.size()), options.chunk.data()),
                  0);
        if (options.deflate) ASSERT_GE(H5Pset_deflate(dcpl, 6), 0);
    }
    H5 ds{H5Dcreate2(loc, name.c_str(), fileType, space, lcpl, dcpl, H5P_DEFAULT), H5Dclose};
    ASSERT_GE(ds.id, 0) << name;
    if (data) ASSERT_GE(H5Dwrite(ds, memType, H5S_ALL, H5S_ALL, H5P_DEFAULT, data), 0) << name;
}

void writeAttribute(hid_t loc, const std::string& object, const std::string& name,
                    const std::vector<double>& values) {
    const hsize_t n = values.size();
    H5 space{H5Screate_simple(1, &n, nullptr), H5Sclose};
    H5 attr{H5Acreate_by_name(loc, object.c_str(), name.c_str(), H5T_IEEE_F64LE, space, H5P_DEFAULT,
                              H5P_DEFAULT, H5P_DEFAULT),
            H5Aclose};
    ASSERT_GE(attr.id, 0) << object << " " << name;
    ASSERT_GE(H5Awrite(attr, H5T_NATIVE_DOUBLE, values.data()), 0);
}

template <class T>
std::vector<hsize_t> shapeOf(const Index3& d) {
    return {hsize_t(d.z), hsize_t(d.y), hsize_t(d.x)};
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

VolumeInfo makeInfo(const Index3& dims, ScalarType type) {
    VolumeInfo info;
    info.geometry.dims = dims;
    info.geometry.spacingMm = {0.5, 0.25, 1.5};
    info.geometry.originMm = {-10.0, 3.5, 100.25};
    info.type = type;
    return info;
}

// Writes field<T> through the writer in slabs of uneven thickness.
template <class T>
void writeField(const std::string& path, const VolumeInfo& info,
                const std::vector<Index>& slabs = {1, 5, 13, 2}) {
    auto w = createHdf5Writer(path, info);
    sharpct_test::writeFieldInSlabs<T>(*w, info.geometry.dims, slabs);
}

// ---- Round trips through the writer, every sample type ----------------------------------

template <class T>
class Hdf5RoundTrip : public Hdf5VolumeTest {};
TYPED_TEST_SUITE(Hdf5RoundTrip, sharpct_test::AllSampleTypes);

TYPED_TEST(Hdf5RoundTrip, WriterOutputReadsBackExactly) {
    using T = TypeParam;
    // More than one 64-voxel chunk along x and z, with partial edge chunks.
    VolumeInfo info = makeInfo({70, 20, 67}, sharpct::scalarTypeOf<T>());
    info.isovalueHint = 123.5;
    info.keyValues = {{"scanner", "XT H 225"}, {"note", "slab, by slab"}};
    const std::string path = this->file("v.h5");
    writeField<T>(path, info);

    auto r = openHdf5Volume(path, "");
    EXPECT_EQ(r->info().geometry.dims, info.geometry.dims);
    EXPECT_EQ(r->info().type, info.type);
    EXPECT_EQ(r->info().geometry.spacingMm, info.geometry.spacingMm);
    EXPECT_EQ(r->info().geometry.originMm, info.geometry.originMm);
    ASSERT_TRUE(r->info().isovalueHint.has_value());
    EXPECT_EQ(*r->info().isovalueHint, 123.5);
    EXPECT_EQ(r->info().keyValues, info.keyValues);
    EXPECT_EQ(r->info().format, "hdf5");
    EXPECT_EQ(r->info().sourcePath, path);
    expectAllPatterns<T>(*r);

    // Named explicitly, with and without the leading slash.
    expectBox<T>(*openHdf5Volume(path, "/volume"), Box{{3, 4, 5}, {60, 19, 66}});
    expectBox<T>(*openHdf5Volume(path, "volume"), Box{{3, 4, 5}, {60, 19, 66}});
}

TEST_F(Hdf5VolumeTest, WriterMakesAChunkedVolumeDatasetWithAttributes) {
    const VolumeInfo info = makeInfo({70, 20, 67}, ScalarType::UInt16);
    const std::string path = file("v.h5");
    writeField<std::uint16_t>(path, info);

    H5 f{H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT), H5Fclose};
    ASSERT_GE(f.id, 0);
    H5 ds{H5Dopen2(f, "/volume", H5P_DEFAULT), H5Dclose};
    ASSERT_GE(ds.id, 0);
    H5 dcpl{H5Dget_create_plist(ds), H5Pclose};
    EXPECT_EQ(H5Pget_layout(dcpl), H5D_CHUNKED);
    hsize_t chunk[3] = {};
    ASSERT_EQ(H5Pget_chunk(dcpl, 3, chunk), 3);
    EXPECT_EQ(chunk[0], 64u);
    EXPECT_EQ(chunk[1], 20u);  // bounded by the dims
    EXPECT_EQ(chunk[2], 64u);
    H5 type{H5Dget_type(ds), H5Tclose};
    EXPECT_GT(H5Tequal(type, H5T_STD_U16LE), 0);
    H5 attr{H5Aopen(ds, "element_size_um", H5P_DEFAULT), H5Aclose};
    double um[3] = {};
    ASSERT_GE(H5Aread(attr, H5T_NATIVE_DOUBLE, um), 0);
    EXPECT_DOUBLE_EQ(um[0], 1500.0);  // z, y, x in micrometres
    EXPECT_DOUBLE_EQ(um[1], 250.0);
    EXPECT_DOUBLE_EQ(um[2], 500.0);
    EXPECT_EQ(H5Aexists(ds, "isovalue"), 0);  // no hint given
}

TEST_F(Hdf5VolumeTest, WriterIsDeterministicWhateverTheSlabs) {
    VolumeInfo info = makeInfo({70, 20, 67}, ScalarType::Float32);
    info.isovalueHint = 0.5;
    writeField<float>(file("a.h5"), info, {1});
    writeField<float>(file("b.h5"), info, {67});
    writeField<float>(file("c.h5"), info, {3, 11});
    const std::string a = readBytes(file("a.h5"));
    EXPECT_FALSE(a.empty());
    EXPECT_TRUE(a == readBytes(file("b.h5")));
    EXPECT_TRUE(a == readBytes(file("c.h5")));
}

TEST_F(Hdf5VolumeTest, BytesReadCountsTheBoxes) {
    const VolumeInfo info = makeInfo({10, 9, 8}, ScalarType::Int16);
    writeField<std::int16_t>(file("v.h5"), info);
    auto r = openHdf5Volume(file("v.h5"), "");
    EXPECT_EQ(r->bytesRead(), 0u);
    expectBox<std::int16_t>(*r, Box{{0, 0, 0}, {10, 9, 8}});
    EXPECT_EQ(r->bytesRead(), 10u * 9 * 8 * 2);
    expectBox<std::int16_t>(*r, Box{{1, 1, 1}, {3, 4, 5}});
    EXPECT_EQ(r->bytesRead(), 10u * 9 * 8 * 2 + 2 * 3 * 4 * 2);
}

// ---- Files written by hand ------------------------------------------------------------------

TEST_F(Hdf5VolumeTest, ContiguousBigEndianDatasetInAGroupWithMetaImageAttributes) {
    const Index3 d{23, 17, 19};
    const std::string path = file("scan.h5");
    {
        H5 f{createFile(path), H5Fclose};
        const auto v = field<std::uint16_t>(Box{{0, 0, 0}, d});
        writeDataset(f, "/scan/data", H5T_STD_U16BE, H5T_NATIVE_UINT16, shapeOf<std::uint16_t>(d),
                     v.data());
        // Other datasets that are not volumes: the reader must pick the only 3-D one.
        const std::vector<float> preview(17 * 23, 1.0f);
        writeDataset(f, "/scan/preview", H5T_IEEE_F32LE, H5T_NATIVE_FLOAT, {17, 23},
                     preview.data());
        const std::vector<double> angles(5, 0.5);
        writeDataset(f, "/meta/angles", H5T_IEEE_F64LE, H5T_NATIVE_DOUBLE, {5}, angles.data());
        writeAttribute(f, "/", "ElementSpacing", {0.1, 0.2, 0.3});
        writeAttribute(f, "/", "Offset", {1.0, 2.0, 3.0});
    }
    auto r = openHdf5Volume(path, "");
    EXPECT_EQ(r->info().geometry.dims, d);
    EXPECT_EQ(r->info().type, ScalarType::UInt16);
    EXPECT_EQ(r->info().geometry.spacingMm, (sharpct::Vec3d{0.1, 0.2, 0.3}));
    EXPECT_EQ(r->info().geometry.originMm, (sharpct::Vec3d{1.0, 2.0, 3.0}));
    EXPECT_FALSE(r->info().isovalueHint.has_value());
    expectAllPatterns<std::uint16_t>(*r);
    expectBox<std::uint16_t>(*openHdf5Volume(path, "/scan/data"), Box{{0, 0, 0}, d});
}

TEST_F(Hdf5VolumeTest, ChunkedCompressedFloatWithFijiAttributes) {
    if (H5Zfilter_avail(H5Z_FILTER_DEFLATE) <= 0) GTEST_SKIP() << "HDF5 without deflate";
    const Index3 d{37, 29, 31};
    const std::string path = file("recon.h5");
    {
        H5 f{createFile(path), H5Fclose};
        const auto v = field<float>(Box{{0, 0, 0}, d});
        // Chunks that divide no axis, and are thin in z like a slab-friendly writer's.
        writeDataset(f, "/recon", H5T_IEEE_F32LE, H5T_NATIVE_FLOAT, shapeOf<float>(d), v.data(),
                     {{5, 8, 16}, true});
        // Fiji's convention on the dataset (z, y, x micrometres) beats the root's spacing.
        writeAttribute(f, "/recon", "element_size_um", {300.0, 200.0, 100.0});
        writeAttribute(f, "/", "spacing", {9.0, 9.0, 9.0});
        writeAttribute(f, "/", "isovalue", {0.75});
        writeAttribute(f, "/recon", "origin", {-1.0, -2.0, -3.0});
    }
    auto r = openHdf5Volume(path, "recon");
    EXPECT_EQ(r->info().type, ScalarType::Float32);
    EXPECT_DOUBLE_EQ(r->info().geometry.spacingMm[0], 0.1);
    EXPECT_DOUBLE_EQ(r->info().geometry.spacingMm[1], 0.2);
    EXPECT_DOUBLE_EQ(r->info().geometry.spacingMm[2], 0.3);
    EXPECT_EQ(r->info().geometry.originMm, (sharpct::Vec3d{-1.0, -2.0, -3.0}));
    ASSERT_TRUE(r->info().isovalueHint.has_value());
    EXPECT_EQ(*r->info().isovalueHint, 0.75);
    expectAllPatterns<float>(*r);
}

TEST_F(Hdf5VolumeTest, ChunkedBigEndianIntegersOfEveryWidth) {
    const Index3 d{13, 11, 9};
    const std::string path = file("ints.h5");
    {
        H5 f{createFile(path), H5Fclose};
        const auto i8 = field<std::int8_t>(Box{{0, 0, 0}, d});
        const auto i16 = field<std::int16_t>(Box{{0, 0, 0}, d});
        const auto u32 = field<std::uint32_t>(Box{{0, 0, 0}, d});
        const auto f64 = field<double>(Box{{0, 0, 0}, d});
        const DatasetOptions chunked{{4, 4, 4}, false};
        writeDataset(f, "/i8", H5T_STD_I8BE, H5T_NATIVE_INT8, shapeOf<std::int8_t>(d), i8.data(),
                     chunked);
        writeDataset(f, "/i16", H5T_STD_I16BE, H5T_NATIVE_INT16, shapeOf<std::int16_t>(d),
                     i16.data(), chunked);
        writeDataset(f, "/u32", H5T_STD_U32BE, H5T_NATIVE_UINT32, shapeOf<std::uint32_t>(d),
                     u32.data(), chunked);
        writeDataset(f, "/f64", H5T_IEEE_F64BE, H5T_NATIVE_DOUBLE, shapeOf<double>(d), f64.data(),
                     chunked);
        writeAttribute(f, "/", "spacing", {1.0, 1.0, 1.0});
    }
    auto r8 = openHdf5Volume(path, "/i8");
    EXPECT_EQ(r8->info().type, ScalarType::Int8);
    expectAllPatterns<std::int8_t>(*r8);
    auto r16 = openHdf5Volume(path, "/i16");
    EXPECT_EQ(r16->info().type, ScalarType::Int16);
    expectAllPatterns<std::int16_t>(*r16);
    auto r32 = openHdf5Volume(path, "/u32");
    EXPECT_EQ(r32->info().type, ScalarType::UInt32);
    expectAllPatterns<std::uint32_t>(*r32);
    auto r64 = openHdf5Volume(path, "/f64");
    EXPECT_EQ(r64->info().type, ScalarType::Float64);
    expectAllPatterns<double>(*r64);
}

TEST_F(Hdf5VolumeTest, DatasetAttributesOverrideRootOnes) {
    const Index3 d{4, 3, 2};
    const std::string path = file("v.h5");
    {
        H5 f{createFile(path), H5Fclose};
        const auto v = field<std::uint8_t>(Box{{0, 0, 0}, d});
        writeDataset(f, "/v", H5T_STD_U8LE, H5T_NATIVE_UINT8, shapeOf<std::uint8_t>(d), v.data());
        writeAttribute(f, "/", "spacing", {1.0, 2.0, 3.0});
        writeAttribute(f, "/", "isovalue", {7.0});
        writeAttribute(f, "/v", "spacing", {4.0, 5.0, 6.0});
        writeAttribute(f, "/v", "isovalue", {8.0});
    }
    auto r = openHdf5Volume(path, "");
    EXPECT_EQ(r->info().geometry.spacingMm, (sharpct::Vec3d{4.0, 5.0, 6.0}));
    EXPECT_EQ(r->info().isovalueHint.value_or(0), 8.0);
}

TEST_F(Hdf5VolumeTest, StringAttributesBecomeKeyValues) {
    const Index3 d{4, 3, 2};
    const std::string path = file("v.h5");
    {
        H5 f{createFile(path), H5Fclose};
        const auto v = field<std::uint8_t>(Box{{0, 0, 0}, d});
        writeDataset(f, "/v", H5T_STD_U8LE, H5T_NATIVE_UINT8, shapeOf<std::uint8_t>(d), v.data());
        writeAttribute(f, "/v", "spacing", {1.0, 1.0, 1.0});
        // As h5py writes a str: variable-length UTF-8.
        H5 type{H5Tcopy(H5T_C_S1), H5Tclose};
        H5Tset_size(type, H5T_VARIABLE);
        H5Tset_cset(type, H5T_CSET_UTF8);
        H5 space{H5Screate(H5S_SCALAR), H5Sclose};
        H5 attr{H5Acreate_by_name(f, "/v", "operator", type, space, H5P_DEFAULT, H5P_DEFAULT,
                                  H5P_DEFAULT),
                H5Aclose};
        const char* text = "J\xc3\xb6rg";
        ASSERT_GE(H5Awrite(attr, type, &text), 0);
    }
    auto r = openHdf5Volume(path, "");
    EXPECT_EQ(r->info().keyValues,
              (std::map<std::string, std::string>{{"operator", "J\xc3\xb6rg"}}));
}

TEST_F(Hdf5VolumeTest, MissingSpacingWarnsAndUsesOne) {
    const Index3 d{4, 3, 2};
    const std::string path = file("nospacing.h5");
    {
        H5 f{createFile(path), H5Fclose};
        const auto v = field<std::uint8_t>(Box{{0, 0, 0}, d});
        writeDataset(f, "/v", H5T_STD_U8LE, H5T_NATIVE_UINT8, shapeOf<std::uint8_t>(d), v.data());
    }
    ::testing::internal::CaptureStderr();
    auto r = openHdf5Volume(path, "");
    const std::string err = ::testing::internal::GetCapturedStderr();
    EXPECT_EQ(r->info().geometry.spacingMm, (sharpct::Vec3d{1.0, 1.0, 1.0}));
    EXPECT_EQ(r->info().geometry.originMm, (sharpct::Vec3d{0.0, 0.0, 0.0}));
    EXPECT_NE(err.find("warning"), std::string::npos) << err;
    EXPECT_NE(err.find(path), std::string::npos) << err;
    EXPECT_NE(err.find("spacing"), std::string::npos) << err;
}

// ---- Bad input --------------------------------------------------------------------------

TEST_F(Hdf5VolumeTest, MissingFile) {
    const std::string path = file("absent.h5");
    expectThrows<IoError>([&] { openHdf5Volume(path, ""); }, {path, "does not exist"});
}

TEST_F(Hdf5VolumeTest, NotAnHdf5File) {
    const std::string path = file("text.h5");
    std::ofstream(path) << "this is not HDF5\n";
    expectThrows<FormatError>([&] { openHdf5Volume(path, ""); }, {path, "not an HDF5 file"});
}

// One file holding datasets of several ranks and types, for the error tests below.
std::string makeMixedFile(const std::string& path) {
    H5 f{createFile(path), H5Fclose};
    writeDataset(f, "/image", H5T_STD_U8LE, H5T_NATIVE_UINT8, {4, 5}, nullptr);
    writeDataset(f, "/series", H5T_STD_U8LE, H5T_NATIVE_UINT8, {2, 3, 4, 5}, nullptr);
    writeDataset(f, "/a", H5T_STD_U8LE, H5T_NATIVE_UINT8, {2, 3, 4}, nullptr);
    writeDataset(f, "/group/b", H5T_STD_U16LE, H5T_NATIVE_UINT16, {3, 3, 3}, nullptr);
    writeDataset(f, "/wide", H5T_STD_I64LE, H5T_NATIVE_INT64, {3, 3, 3}, nullptr);
    writeDataset(f, "/half", H5T_IEEE_F32LE, H5T_NATIVE_FLOAT, {3, 3, 3}, nullptr);
    writeAttribute(f, "/half", "spacing", {1.0, 2.0});  // one value short
    return path;
}

TEST_F(Hdf5VolumeTest, MissingDataset) {
    const std::string path = makeMixedFile(file("mixed.h5"));
    expectThrows<FormatError>([&] { openHdf5Volume(path, "/nope"); }, {path, "'/nope'", "/a"});
    expectThrows<FormatError>([&] { openHdf5Volume(path, "/nogroup/nope"); },
                              {path, "'/nogroup/nope'"});
}

TEST_F(Hdf5VolumeTest, WrongRank) {
    const std::string path = makeMixedFile(file("mixed.h5"));
    expectThrows<FormatError>([&] { openHdf5Volume(path, "/image"); },
                              {path, "'/image'", "2-D", "(4, 5)", "3-D"});
    expectThrows<FormatError>([&] { openHdf5Volume(path, "/series"); },
                              {path, "'/series'", "4-D", "3-D"});
}

TEST_F(Hdf5VolumeTest, GroupIsNotADataset) {
    const std::string path = makeMixedFile(file("mixed.h5"));
    expectThrows<FormatError>([&] { openHdf5Volume(path, "/group"); },
                              {path, "'/group'", "not a dataset"});
}

TEST_F(Hdf5VolumeTest, SeveralVolumesNeedAName) {
    const std::string path = makeMixedFile(file("mixed.h5"));
    expectThrows<FormatError>([&] { openHdf5Volume(path, ""); },
                              {path, "several 3-D datasets", "/a", "/group/b", path + ":/"});
    EXPECT_EQ(openHdf5Volume(path, "/group/b")->info().type, ScalarType::UInt16);
}

TEST_F(Hdf5VolumeTest, NoVolumeAtAll) {
    const std::string path = file("flat.h5");
    {
        H5 f{createFile(path), H5Fclose};
        writeDataset(f, "/image", H5T_STD_U8LE, H5T_NATIVE_UINT8, {4, 5}, nullptr);
    }
    expectThrows<FormatError>([&] { openHdf5Volume(path, ""); },
                              {path, "no 3-D dataset", "/image"});
    const std::string empty = file("empty.h5");
    { H5 f{createFile(empty), H5Fclose}; }
    expectThrows<FormatError>([&] { openHdf5Volume(empty, ""); }, {empty, "no 3-D dataset"});
}

TEST_F(Hdf5VolumeTest, UnsupportedType) {
    const std::string path = makeMixedFile(file("mixed.h5"));
    expectThrows<FormatError>([&] { openHdf5Volume(path, "/wide"); },
                              {path, "'/wide'", "unsupported type", "int64"});
}

TEST_F(Hdf5VolumeTest, BadSpacingAttribute) {
    const std::string path = makeMixedFile(file("mixed.h5"));
    expectThrows<FormatError>([&] { openHdf5Volume(path, "/half"); },
                              {path, "'/half'", "'spacing'", "(1, 2)"});
}

TEST_F(Hdf5VolumeTest, NonFiniteSamplesNameTheFile) {
    const Index3 d{5, 4, 3};
    const std::string path = file("nan.h5");
    {
        H5 f{createFile(path), H5Fclose};
        std::vector<float> v = field<float>(Box{{0, 0, 0}, d});
        v[static_cast<std::size_t>(2 + 5 * (3 + 4 * 1))] = std::numeric_limits<float>::quiet_NaN();
        writeDataset(f, "/v", H5T_IEEE_F32LE, H5T_NATIVE_FLOAT, shapeOf<float>(d), v.data());
        writeAttribute(f, "/", "spacing", {1.0, 1.0, 1.0});
    }
    auto r = openHdf5Volume(path, "");
    std::vector<float> out(static_cast<std::size_t>(d.volume()));
    expectThrows<FormatError>([&] { r->readBox(Box{{0, 0, 0}, d}, out.data()); }, {path});
    // A box without the bad voxel reads fine.
    expectBox<float>(*r, Box{{0, 0, 0}, {5, 4, 1}});
}

TEST_F(Hdf5VolumeTest, MissingFilterIsReportedAtOpen) {
    // A stand-in for a plugin filter (Blosc, LZ4, ...) present when the file was written and
    // absent when it is read.
    constexpr H5Z_filter_t kFilter = 300;  // the range HDF5 reserves for tests
    const H5Z_class2_t cls = {H5Z_CLASS_T_VERS,
                              kFilter,
                              1,
                              1,
                              "sharpct test filter",
                              nullptr,
                              nullptr,
                              [](unsigned, std::size_t, const unsigned[], std::size_t nbytes,
                                 std::size_t*, void**) -> std::size_t { return nbytes; }};
    ASSERT_GE(H5Zregister(&cls), 0);
    const Index3 d{8, 8, 8};
    const std::string path = file("filtered.h5");
    {
        H5 f{createFile(path), H5Fclose};
        H5 space{H5Screate_simple(3, shapeOf<std::uint8_t>(d).data(), nullptr), H5Sclose};
        H5 dcpl{H5Pcreate(H5P_DATASET_CREATE), H5Pclose};
        const hsize_t chunk[3] = {4, 4, 4};
        H5Pset_chunk(dcpl, 3, chunk);
        ASSERT_GE(H5Pset_filter(dcpl, kFilter, H5Z_FLAG_MANDATORY, 0, nullptr), 0);
        H5 ds{H5Dcreate2(f, "/v", H5T_STD_U8LE, space, H5P_DEFAULT, dcpl, H5P_DEFAULT), H5Dclose};
        const auto v = field<std::uint8_t>(Box{{0, 0, 0}, d});
        ASSERT_GE(H5Dwrite(ds, H5T_NATIVE_UINT8, H5S_ALL, H5S_ALL, H5P_DEFAULT, v.data()), 0);
    }
    ASSERT_GE(H5Zunregister(kFilter), 0);
    expectThrows<FormatError>([&] { openHdf5Volume(path, ""); },
                              {path, "'/v'", "filter 300", "sharpct test filter"});
}

TEST_F(Hdf5VolumeTest, ADatasetNeverWrittenIsRefusedAtOpenAndAConstantOneIsRead) {
    // Unwritten chunks read as the fill value: a 1 KB file would stand for 32 MB of samples
    // (or 108 GB at 3000^3). A written volume of zeros, deflated at ~1000:1, is a volume.
    const Index3 d{200, 200, 200};
    const std::string empty = file("unwritten.h5"), zeros = file("zeros.h5");
    {
        H5 f{createFile(empty), H5Fclose};
        writeDataset(f, "/volume", H5T_IEEE_F32LE, H5T_NATIVE_FLOAT, shapeOf<float>(d), nullptr,
                     {{8, 200, 200}, false});
    }
    expectThrows<FormatError>([&] { openHdf5Volume(empty, ""); },
                              {empty, "stores 0 bytes for 32000000 bytes", "never written"});
    if (H5Zfilter_avail(H5Z_FILTER_DEFLATE) <= 0) GTEST_SKIP() << "HDF5 without deflate";
    {
        const std::vector<float> v(static_cast<std::size_t>(d.x * d.y * d.z), 0.0f);
        H5 f{createFile(zeros), H5Fclose};
        writeDataset(f, "/volume", H5T_IEEE_F32LE, H5T_NATIVE_FLOAT, shapeOf<float>(d), v.data(),
                     {{8, 200, 200}, true});
    }
    auto r = openHdf5Volume(zeros, "");
    std::vector<float> plane(static_cast<std::size_t>(d.x * d.y), 1.0f);
    r->readBox({{0, 0, 7}, {d.x, d.y, 8}}, plane.data());
    EXPECT_EQ(*std::max_element(plane.begin(), plane.end()), 0.0f);
}

TEST_F(Hdf5VolumeTest, AnUnfilteredChunkStoredShortIsRefusedAtOpen) {
    // A chunk of 4 x 5 x 6 floats (480 bytes) stored as 416 bytes, no filter: libhdf5 would
    // copy the whole chunk out of its 416-byte read, past its buffer (heap garbage in the
    // samples; an ASan report in a sanitized build). The fuzzer's find, rebuilt here.
    const std::string path = file("short-chunk.h5");
    {
        H5 f{createFile(path), H5Fclose};
        writeDataset(f, "/volume", H5T_IEEE_F32LE, H5T_NATIVE_FLOAT, {4, 5, 6}, nullptr, {{4, 5, 6}, false});
        H5 ds{H5Dopen2(f, "/volume", H5P_DEFAULT), H5Dclose};
        const std::vector<float> part(104, 1.0f);
        const hsize_t origin[3] = {0, 0, 0};
        ASSERT_GE(H5Dwrite_chunk(ds, H5P_DEFAULT, 0, origin, part.size() * sizeof(float), part.data()), 0);
    }
    expectThrows<FormatError>([&] { openHdf5Volume(path, ""); },
                              {path, "stores 416 bytes in 1 unfiltered chunks of 480 bytes", "corrupt"});
}

TEST_F(Hdf5VolumeTest, BoxOutsideTheGrid) {
    writeField<std::uint8_t>(file("v.h5"), makeInfo({4, 3, 2}, ScalarType::UInt8));
    auto r = openHdf5Volume(file("v.h5"), "");
    std::vector<std::uint8_t> out(100);
    expectThrows<ValueError>(
        [&] {
            r->readBox(Box{{0, 0, 0}, {4, 3, 3}}, out.data());
        },
        {file("v.h5"), "outside the grid"});
}

TEST_F(Hdf5VolumeTest, WriterRejectsMisuse) {
    const std::string path = file("w.h5");
    const VolumeInfo info = makeInfo({4, 3, 5}, ScalarType::UInt8);
    const std::vector<std::uint8_t> plane(4 * 3 * 5, 1);
    {
        auto w = createHdf5Writer(path, info);
        expectThrows<ValueError>([&] { w->writeSlab(1, 2, plane.data()); }, {path, "out of order"});
        w->writeSlab(0, 2, plane.data());
        expectThrows<ValueError>([&] { w->writeSlab(2, 6, plane.data()); },
                                 {path, "[2, 6)", "past the last plane"});
        expectThrows<ValueError>([&] { w->close(); }, {path, "2 of 5", "incomplete"});
    }
    VolumeInfo bad = info;
    bad.geometry.dims = {0, 3, 5};
    expectThrows<ValueError>([&] { createHdf5Writer(path, bad); }, {path, "positive"});
    expectThrows<IoError>([&] { createHdf5Writer(file("no/such/dir/w.h5"), info); },
                          {"no/such/dir/w.h5"});
}

}  // namespace
