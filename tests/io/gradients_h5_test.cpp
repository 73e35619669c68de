#include "sharpct/io/gradients_h5.hpp"

#include "sharpct/error.hpp"

#include <gtest/gtest.h>
#include <hdf5.h>

#include "support/temp_dir.hpp"

#include <algorithm>
#include <array>
#include <cstring>
#include <chrono>
#include <cstdlib>
#include <fstream>
#include <iterator>
#include <string>
#include <thread>
#include <vector>

namespace fs = std::filesystem;
using sharpct::Box;
using sharpct::FormatError;
using sharpct::GridGeometry;
using sharpct::Index;
using sharpct::Index3;
using sharpct::IoError;
using sharpct::ValueError;
using sharpct::io::GradientCompression;
using sharpct::io::GradientH5Writer;
using sharpct::io::parseGradientCompression;
using sharpct::io::readGradientH5;

namespace {

// Both storages: what does not depend on the storage is tested for each.
const GradientCompression kNone{0}, kDeflate{GradientCompression::kDefaultDeflateLevel};
const std::vector<GradientCompression> kStorages = {kNone, kDeflate};

class GradientH5Test : public sharpct_test::TempDirTest {
protected:
    GradientH5Test() : TempDirTest("sharpct-gradients-h5") {}
};

// Small dims: a chunk holds whole planes (rows of one plane up to 32 Ki vertices).
GridGeometry testGeometry() {
    GridGeometry g;
    g.dims = {37, 34, 41};
    g.spacingMm = {0.5, 0.25, 1.5};
    g.originMm = {-10.0, 3.5, 100.25};
    return g;
}

// A distinct value per vertex and component, so a misplaced box or axis shows up.
float gradientValue(const Index3& p, int c) {
    return static_cast<float>(p.x) + 0.001f * static_cast<float>(p.y) +
           1000.0f * static_cast<float>(p.z) + 0.25f * static_cast<float>(c) + 0.125f;
}
std::uint8_t reliableValue(const Index3& p) { return (p.x + 2 * p.y + 3 * p.z) % 3 == 0; }

void writeBoxOfField(GradientH5Writer& w, const Box& b) {
    std::vector<float> g;
    std::vector<std::uint8_t> r;
    sharpct::forEach(b, [&](const Index3& p) {
        for (int c = 0; c < 3; ++c) g.push_back(gradientValue(p, c));
        r.push_back(reliableValue(p));
    });
    w.writeBox(b, g.data(), r.data());
}

std::string readBytes(const fs::path& p) {
    std::ifstream in(p, std::ios::binary);
    return {std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
}

void expectField(const fs::path& path, const GridGeometry& g) {
    const auto got = readGradientH5(path);
    EXPECT_EQ(got.geom.dims, g.dims);
    EXPECT_EQ(got.geom.spacingMm, g.spacingMm);
    EXPECT_EQ(got.geom.originMm, g.originMm);
    ASSERT_EQ(got.gradient.size(), static_cast<std::size_t>(g.vertexCount()) * 3);
    ASSERT_EQ(got.reliable.size(), static_cast<std::size_t>(g.vertexCount()));
    int failures = 0;
    sharpct::forEach(g.vertexBox(), [&](const Index3& p) {
        const auto i = static_cast<std::size_t>(g.linearVertex(p));
        for (int c = 0; c < 3; ++c) {
            if (got.gradient[3 * i + c] != gradientValue(p, c) && failures++ < 5)
                ADD_FAILURE() << "gradient at (" << p.x << "," << p.y << "," << p.z << ")[" << c
                              << "] = " << got.gradient[3 * i + c];
        }
        if (got.reliable[i] != reliableValue(p) && failures++ < 5)
            ADD_FAILURE() << "reliable at (" << p.x << "," << p.y << "," << p.z << ")";
    });
}

// Splits the grid at (sx, sy, sz) into 8 boxes of odd, unequal sizes.
std::vector<Box> eightBoxes(const GridGeometry& g, Index3 s) {
    std::vector<Box> boxes;
    const Index3 n = g.dims;
    for (int k = 0; k < 2; ++k)
        for (int j = 0; j < 2; ++j)
            for (int i = 0; i < 2; ++i)
                boxes.push_back({{i ? s.x : 0, j ? s.y : 0, k ? s.z : 0},
                                 {i ? n.x : s.x, j ? n.y : s.y, k ? n.z : s.z}});
    return boxes;
}

template <class F>
void expectMessage(F&& f, const std::string& part1, const std::string& part2) {
    try {
        f();
        FAIL() << "expected an exception mentioning '" << part2 << "'";
    } catch (const sharpct::Error& e) {
        const std::string msg = e.what();
        EXPECT_NE(msg.find(part1), std::string::npos) << msg;
        EXPECT_NE(msg.find(part2), std::string::npos) << msg;
    }
}

bool havePythonH5py() {
    return std::system("/usr/bin/python3 -c 'import h5py, numpy' >/dev/null 2>&1") == 0;
}


// Owns an HDF5 identifier in these tests, which read the layout with the C API itself.
struct H5Id {
    hid_t id;
    herr_t (*closer)(hid_t);
    H5Id(hid_t i, herr_t (*c)(hid_t)) : id(i), closer(c) {}
    H5Id(const H5Id&) = delete;
    H5Id& operator=(const H5Id&) = delete;
    ~H5Id() {
        if (id >= 0) closer(id);
    }
};

template <class T>
std::vector<T> readNumberAttribute(hid_t loc, const char* name, hid_t memType) {
    H5Id attr(H5Aopen(loc, name, H5P_DEFAULT), H5Aclose);
    if (attr.id < 0) {
        ADD_FAILURE() << "no attribute '" << name << "'";
        return {};
    }
    H5Id space(H5Aget_space(attr.id), H5Sclose);
    EXPECT_EQ(H5Sget_simple_extent_ndims(space.id), 1) << name;
    std::vector<T> v(static_cast<std::size_t>(H5Sget_simple_extent_npoints(space.id)));
    EXPECT_GE(H5Aread(attr.id, memType, v.data()), 0) << name;
    return v;
}

// True when both paths name the same object (hard links to one dataset).
bool sameObject(hid_t file, const char* a, const char* b) {
#if H5_VERSION_GE(1, 12, 0)
    H5O_info2_t ia, ib;
    if (H5Oget_info_by_name3(file, a, &ia, H5O_INFO_BASIC, H5P_DEFAULT) < 0 ||
        H5Oget_info_by_name3(file, b, &ib, H5O_INFO_BASIC, H5P_DEFAULT) < 0)
        return false;
    int cmp = 1;
    return H5Otoken_cmp(file, &ia.token, &ib.token, &cmp) >= 0 && cmp == 0;
#else
    H5O_info_t ia, ib;
    if (H5Oget_info_by_name2(file, a, &ia, H5O_INFO_BASIC, H5P_DEFAULT) < 0 ||
        H5Oget_info_by_name2(file, b, &ib, H5O_INFO_BASIC, H5P_DEFAULT) < 0)
        return false;
    return ia.fileno == ib.fileno && ia.addr == ib.addr;
#endif
}

}  // namespace

TEST_F(GradientH5Test, CompressionIsNoneOrDeflateAtALevel) {
    EXPECT_EQ(parseGradientCompression("none"), kNone);
    EXPECT_EQ(parseGradientCompression("deflate"), kDeflate);
    EXPECT_EQ(kDeflate.deflateLevel, 1);
    for (int level = 1; level <= 9; ++level) {
        const std::string text = "deflate:" + std::to_string(level);
        EXPECT_EQ(parseGradientCompression(text).deflateLevel, level);
        EXPECT_EQ(toString(parseGradientCompression(text)), text);
    }
    EXPECT_EQ(toString(kNone), "none");
    EXPECT_EQ(toString(kDeflate), "deflate:1");
    for (const char* bad : {"", "deflate:0", "deflate:10", "deflate:", "deflate:x", "gzip", "Deflate",
                            "none:1", "deflate 1"})
        expectMessage([&] { parseGradientCompression(bad); }, "--gradients-compression",
                      "none, deflate or deflate:L");
    EXPECT_THROW(GradientH5Writer(mDir / "level.h5", testGeometry(), GradientCompression{10}), ValueError);
    EXPECT_THROW(GradientH5Writer(mDir / "level.h5", testGeometry(), GradientCompression{-1}), ValueError);
}

TEST_F(GradientH5Test, RoundTripOneBox) {
    for (const GradientCompression& c : kStorages) {
        SCOPED_TRACE(toString(c));
        const GridGeometry g = testGeometry();
        const fs::path p = mDir / "one.h5";
        GradientH5Writer w(p, g, c);
        writeBoxOfField(w, g.vertexBox());
        w.close();
        expectField(p, g);
    }
}

TEST_F(GradientH5Test, BytesDoNotDependOnTheBoxDecomposition) {
    for (const GradientCompression& c : kStorages) {
        SCOPED_TRACE(toString(c));
        const GridGeometry g = testGeometry();
        const fs::path one = mDir / "one.h5", eight = mDir / "eight.h5", slabs = mDir / "slabs.h5";
        {
            GradientH5Writer w(one, g, c);
            writeBoxOfField(w, g.vertexBox());
            w.close();
        }
        // Object time stamps have a resolution of one second; make sure one would differ.
        std::this_thread::sleep_for(std::chrono::milliseconds(1100));
        {
            GradientH5Writer w(eight, g, c);
            std::vector<Box> boxes = eightBoxes(g, {13, 17, 21});
            // Sizes 13/24, 17/17, 21/20: odd and unequal. Written in a scrambled order.
            for (int i : {5, 2, 7, 0, 3, 6, 1, 4}) writeBoxOfField(w, boxes[i]);
            w.close();
        }
        {
            GradientH5Writer w(slabs, g, c);
            for (Index z = g.dims.z; z > 0; z -= 3)  // z slabs of 3, top down
                writeBoxOfField(w, {{0, 0, std::max<Index>(z - 3, 0)}, {g.dims.x, g.dims.y, z}});
            w.close();
        }
        expectField(eight, g);
        const std::string a = readBytes(one);
        EXPECT_FALSE(a.empty());
        EXPECT_TRUE(a == readBytes(eight)) << "one box vs 8 boxes: files differ";
        EXPECT_TRUE(a == readBytes(slabs)) << "one box vs z slabs: files differ";
    }
}

TEST_F(GradientH5Test, FileIsAlsoAVtkHdfImageDataWhosePointDataAreLinksToTheDatasets) {
    GridGeometry rotated = testGeometry();
    // Grid x along world y, grid y along world -x: D = [[0,-1,0],[1,0,0],[0,0,1]].
    rotated.directions = {{{0.0, 1.0, 0.0}, {-1.0, 0.0, 0.0}, {0.0, 0.0, 1.0}}};
    const std::vector<double> identity = {1, 0, 0, 0, 1, 0, 0, 0, 1};
    const std::vector<double> rotatedRows = {0, -1, 0, 1, 0, 0, 0, 0, 1};
    for (const auto& [g, direction] :
         {std::pair{testGeometry(), identity}, std::pair{rotated, rotatedRows}}) {
        SCOPED_TRACE(g.axisAligned() ? "axis-aligned grid" : "rotated grid");
        const fs::path p = mDir / "vtkhdf.h5";
        {
            GradientH5Writer w(p, g);
            writeBoxOfField(w, g.vertexBox());
            w.close();
        }
        H5Id file(H5Fopen(p.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT), H5Fclose);
        ASSERT_GE(file.id, 0);
        H5Id group(H5Gopen2(file.id, "/VTKHDF", H5P_DEFAULT), H5Gclose);
        ASSERT_GE(group.id, 0) << "no group /VTKHDF";

        EXPECT_EQ(readNumberAttribute<std::int64_t>(group.id, "Version", H5T_NATIVE_INT64),
                  (std::vector<std::int64_t>{1, 0}));
        EXPECT_EQ(readNumberAttribute<std::int64_t>(group.id, "WholeExtent", H5T_NATIVE_INT64),
                  (std::vector<std::int64_t>{0, 36, 0, 33, 0, 40}));
        EXPECT_EQ(readNumberAttribute<double>(group.id, "Origin", H5T_NATIVE_DOUBLE),
                  (std::vector<double>{-10.0, 3.5, 100.25}));
        EXPECT_EQ(readNumberAttribute<double>(group.id, "Spacing", H5T_NATIVE_DOUBLE),
                  (std::vector<double>{0.5, 0.25, 1.5}));
        EXPECT_EQ(readNumberAttribute<double>(group.id, "Direction", H5T_NATIVE_DOUBLE),
                  direction);

        // Type: a scalar fixed-length ASCII string of exactly its 9 characters.
        {
            H5Id attr(H5Aopen(group.id, "Type", H5P_DEFAULT), H5Aclose);
            ASSERT_GE(attr.id, 0) << "no attribute 'Type'";
            H5Id type(H5Aget_type(attr.id), H5Tclose);
            H5Id space(H5Aget_space(attr.id), H5Sclose);
            EXPECT_EQ(H5Tget_class(type.id), H5T_STRING);
            EXPECT_EQ(H5Tis_variable_str(type.id), 0);
            EXPECT_EQ(H5Tget_cset(type.id), H5T_CSET_ASCII);
            EXPECT_EQ(H5Sget_simple_extent_type(space.id), H5S_SCALAR);
            EXPECT_EQ(H5Aget_storage_size(attr.id), 9u);
            std::array<char, 9> text{};
            ASSERT_EQ(H5Tget_size(type.id), text.size());
            ASSERT_GE(H5Aread(attr.id, type.id, text.data()), 0);
            EXPECT_EQ(std::string(text.data(), text.size()), "ImageData");
        }

        // PointData holds exactly two hard links, to the root datasets.
        H5Id pointData(H5Gopen2(file.id, "/VTKHDF/PointData", H5P_DEFAULT), H5Gclose);
        ASSERT_GE(pointData.id, 0) << "no group /VTKHDF/PointData";
        H5G_info_t info;
        ASSERT_GE(H5Gget_info(pointData.id, &info), 0);
        EXPECT_EQ(info.nlinks, 2u);
        for (const char* name : {"gradient", "reliable"}) {
            const std::string link = std::string("/VTKHDF/PointData/") + name;
            const std::string target = std::string("/") + name;
            H5L_info_t linkInfo;
            ASSERT_GE(H5Lget_info(file.id, link.c_str(), &linkInfo, H5P_DEFAULT), 0) << link;
            EXPECT_EQ(linkInfo.type, H5L_TYPE_HARD) << link;
            EXPECT_TRUE(sameObject(file.id, link.c_str(), target.c_str())) << link;
        }
        // Through the link, the data is the field written (x fastest, components last).
        H5Id ds(H5Dopen2(file.id, "/VTKHDF/PointData/gradient", H5P_DEFAULT), H5Dclose);
        ASSERT_GE(ds.id, 0);
        std::vector<float> values(static_cast<std::size_t>(g.vertexCount()) * 3);
        ASSERT_GE(H5Dread(ds.id, H5T_NATIVE_FLOAT, H5S_ALL, H5S_ALL, H5P_DEFAULT, values.data()),
                  0);
        const Index3 q{36, 1, 40};
        const auto i = static_cast<std::size_t>(g.linearVertex(q));
        if (g.axisAligned()) {
            for (int c = 0; c < 3; ++c) EXPECT_EQ(values[3 * i + c], gradientValue(q, c));
        } else {  // world = D g
            EXPECT_EQ(values[3 * i + 0], -gradientValue(q, 1));
            EXPECT_EQ(values[3 * i + 1], gradientValue(q, 0));
            EXPECT_EQ(values[3 * i + 2], gradientValue(q, 2));
        }
    }
}

TEST_F(GradientH5Test, UntouchedVerticesReadAsZero) {
    for (const GradientCompression& c : kStorages) {
        SCOPED_TRACE(toString(c));
        GridGeometry g;
        g.dims = {5, 4, 3};
        const fs::path p = mDir / "partial.h5";
        {
            GradientH5Writer w(p, g, c);
            writeBoxOfField(w, {{1, 1, 1}, {3, 2, 2}});
            writeBoxOfField(w, Box{{2, 2, 2}, {2, 3, 3}});  // empty: writes nothing
        }  // the destructor closes
        const auto got = readGradientH5(p);
        sharpct::forEach(g.vertexBox(), [&](const Index3& q) {
            const auto i = static_cast<std::size_t>(g.linearVertex(q));
            const bool inside = Box{{1, 1, 1}, {3, 2, 2}}.contains(q);
            EXPECT_EQ(got.gradient[3 * i + 1], inside ? gradientValue(q, 1) : 0.0f);
            EXPECT_EQ(got.reliable[i], inside ? reliableValue(q) : 0);
        });
    }
}

TEST_F(GradientH5Test, ChunksAreBoundedBySmallDims) {
    // One vertex thick along z: the chunk must shrink to the grid, not fail.
    for (const GradientCompression& c : kStorages) {
        SCOPED_TRACE(toString(c));
        GridGeometry g;
        g.dims = {40, 3, 1};
        const fs::path p = mDir / "thin.h5";
        {
            GradientH5Writer w(p, g, c);
            writeBoxOfField(w, g.vertexBox());
            w.close();
        }
        expectField(p, g);
    }
}

TEST_F(GradientH5Test, WriterRejectsBadInput) {
    GridGeometry g;
    g.dims = {4, 4, 4};
    const fs::path p = mDir / "bad.h5";
    GradientH5Writer w(p, g);
    std::vector<float> grad(3 * 64);
    std::vector<std::uint8_t> rel(64);
    expectMessage([&] { w.writeBox({{0, 0, 0}, {5, 4, 4}}, grad.data(), rel.data()); }, p.string(),
                  "outside the grid");
    EXPECT_THROW(w.writeBox({{-1, 0, 0}, {2, 2, 2}}, grad.data(), rel.data()), ValueError);
    EXPECT_THROW(w.writeBox({{0, 0, 0}, {2, 2, 2}}, nullptr, rel.data()), ValueError);
    w.close();
    w.close();  // a second call does nothing
    expectMessage([&] { w.writeBox({{0, 0, 0}, {1, 1, 1}}, grad.data(), rel.data()); },
                  p.string(), "after close()");

    GridGeometry empty;
    empty.dims = {0, 4, 4};
    EXPECT_THROW(GradientH5Writer(mDir / "empty.h5", empty), ValueError);
    const fs::path nowhere = mDir / "no" / "such" / "dir.h5";
    expectMessage([&] { GradientH5Writer x(nowhere, g); }, nowhere.string(), "cannot create");
    EXPECT_THROW(GradientH5Writer(nowhere, g), IoError);
}

TEST_F(GradientH5Test, ReaderErrorsNameTheFileAndDataset) {
    const fs::path missing = mDir / "missing.h5";
    expectMessage([&] { readGradientH5(missing); }, missing.string(), "does not exist");
    EXPECT_THROW(readGradientH5(missing), IoError);

    const fs::path text = mDir / "text.h5";
    {
        std::ofstream out(text);
        out << "not hdf5\n";
    }
    expectMessage([&] { readGradientH5(text); }, text.string(), "not an HDF5 file");
    EXPECT_THROW(readGradientH5(text), FormatError);
}

TEST_F(GradientH5Test, ReaderRejectsMissingDatasetsAndWrongShapes) {
    // sharpct's own writer cannot make broken files; h5py makes them in a few lines.
    if (!havePythonH5py()) GTEST_SKIP() << "/usr/bin/python3 with h5py and numpy not found";
    const fs::path noReliable = mDir / "noreliable.h5", shape = mDir / "shape.h5",
                   noDims = mDir / "nodims.h5", intGrad = mDir / "intgrad.h5";
    const std::string script =
        "import h5py, numpy as np\n"
        "def make(path, grad_shape=(3,4,5,3), reliable=True, dims=True, gtype='f4'):\n"
        "    with h5py.File(path, 'w') as f:\n"
        "        if dims: f.attrs['dims'] = np.array([5,4,3], dtype='i8')\n"
        "        f.attrs['spacing'] = np.ones(3)\n"
        "        f.attrs['origin'] = np.zeros(3)\n"
        "        f['gradient'] = np.zeros(grad_shape, dtype=gtype)\n"
        "        if reliable: f['reliable'] = np.zeros((3,4,5), dtype='u1')\n"
        "make('" + noReliable.string() + "', reliable=False)\n"
        "make('" + shape.string() + "', grad_shape=(3,5,4,3))\n"
        "make('" + noDims.string() + "', dims=False)\n"
        "make('" + intGrad.string() + "', gtype='i4')\n";
    const fs::path scriptPath = mDir / "make.py";
    {
        std::ofstream out(scriptPath);
        out << script;
    }
    ASSERT_EQ(std::system(("/usr/bin/python3 " + scriptPath.string()).c_str()), 0);

    expectMessage([&] { readGradientH5(noReliable); }, noReliable.string(),
                  "no dataset '/reliable'");
    EXPECT_THROW(readGradientH5(noReliable), FormatError);
    expectMessage([&] { readGradientH5(shape); }, shape.string(),
                  "dataset '/gradient' has shape (3, 5, 4, 3), expected (3, 4, 5, 3)");
    expectMessage([&] { readGradientH5(noDims); }, noDims.string(), "attribute 'dims'");
    expectMessage([&] { readGradientH5(intGrad); }, intGrad.string(), "expected float32");
}

namespace {

// A grid of several chunk rows a plane (108 rows of 301 vertices, the last one 34 rows) and
// more than one compression batch (2 Mi vertices), so boxes split chunks and batches.
GridGeometry manyChunksGeometry() {
    GridGeometry g;
    g.dims = {301, 250, 30};
    g.spacingMm = {0.1, 0.1, 0.2};
    return g;
}

void writeFile(const fs::path& p, const GridGeometry& g, const std::vector<Box>& boxes,
               const GradientCompression& c) {
    GradientH5Writer w(p, g, c);
    for (const Box& b : boxes) writeBoxOfField(w, b);
    w.close();
}

std::vector<Box> planes(const GridGeometry& g, Index z0, Index z1, Index step) {
    std::vector<Box> boxes;
    for (Index z = z0; z < z1; z += step)
        boxes.push_back({{0, 0, z}, {g.dims.x, g.dims.y, std::min(z1, z + step)}});
    return boxes;
}

// Columns of x | y cuts over planes [z0, z1) in slabs of `step` planes, column by column, as
// the columns engine writes them.
std::vector<Box> columns(const std::vector<Index>& xs, const std::vector<Index>& ys, Index z0,
                         Index z1, Index step) {
    std::vector<Box> boxes;
    for (std::size_t j = 0; j + 1 < ys.size(); ++j)
        for (std::size_t i = 0; i + 1 < xs.size(); ++i)
            for (Index z = z0; z < z1; z += step)
                boxes.push_back({{xs[i], ys[j], z}, {xs[i + 1], ys[j + 1], std::min(z1, z + step)}});
    return boxes;
}

// The filters of a dataset's pipeline, in order, its chunk shape and, with deflate, its level.
std::vector<H5Z_filter_t> filtersOf(hid_t file, const char* name, std::vector<hsize_t>* chunk,
                                    unsigned* deflateLevel = nullptr) {
    H5Id ds(H5Dopen2(file, name, H5P_DEFAULT), H5Dclose);
    H5Id dcpl(H5Dget_create_plist(ds.id), H5Pclose);
    EXPECT_EQ(H5Pget_layout(dcpl.id), H5D_CHUNKED) << name;
    chunk->assign(4, 0);
    chunk->resize(static_cast<std::size_t>(H5Pget_chunk(dcpl.id, 4, chunk->data())));
    std::vector<H5Z_filter_t> filters;
    for (int i = 0; i < H5Pget_nfilters(dcpl.id); ++i) {
        unsigned flags = 0, values[4] = {};
        std::size_t n = 4;
        filters.push_back(H5Pget_filter2(dcpl.id, static_cast<unsigned>(i), &flags, &n, values, 0,
                                         nullptr, nullptr));
        if (filters.back() == H5Z_FILTER_DEFLATE && deflateLevel) *deflateLevel = values[0];
    }
    return filters;
}

}  // namespace

TEST_F(GradientH5Test, BytesDoNotDependOnPlanesColumnsOrBatches) {
    for (const GradientCompression& c : kStorages) {
        SCOPED_TRACE(toString(c));
        const GridGeometry g = manyChunksGeometry();
        const Index nx = g.dims.x, ny = g.dims.y, nz = g.dims.z;
        const fs::path one = mDir / "one.h5";
        writeFile(one, g, {g.vertexBox()}, c);
        expectField(one, g);
        const std::string a = readBytes(one);
        std::vector<Box> mixed = planes(g, 0, 11, 4);  // stored at once, then the rest at close
        for (const Box& b : columns({0, 77, nx}, {0, 160, ny}, 11, nz, 5)) mixed.push_back(b);
        const std::vector<std::pair<const char*, std::vector<Box>>> cases = {
            {"single planes", planes(g, 0, nz, 1)},
            {"slabs of 7 planes", planes(g, 0, nz, 7)},
            {"columns 100 x 120 that split chunks", columns({0, 100, 200, nx}, {0, 120, ny}, 0, nz, 3)},
            {"planes, then columns", mixed},
        };
        for (const auto& [name, boxes] : cases) {
            SCOPED_TRACE(name);
            const fs::path p = mDir / "case.h5";
            writeFile(p, g, boxes, c);
            EXPECT_TRUE(readBytes(p) == a) << "one box vs " << name << ": files differ";
        }
    }
}

TEST_F(GradientH5Test, RowsWiderThanAChunkAreSplitAcrossX) {
    GridGeometry g;
    g.dims = {33000, 3, 2};  // two chunks a row (32768 + 232 columns), one row a chunk
    const fs::path one = mDir / "wide-one.h5", cols = mDir / "wide-columns.h5";
    writeFile(one, g, {g.vertexBox()}, kDeflate);
    writeFile(cols, g, columns({0, 20000, 33000}, {0, 2, 3}, 0, 2, 1), kDeflate);
    expectField(one, g);
    EXPECT_TRUE(readBytes(one) == readBytes(cols));
    H5Id file(H5Fopen(one.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT), H5Fclose);
    std::vector<hsize_t> chunk;
    filtersOf(file.id, "/gradient", &chunk);
    EXPECT_EQ(chunk, (std::vector<hsize_t>{1, 1, 32768, 3}));
}

TEST_F(GradientH5Test, NoneStoresCubicChunksAsTheyAreDeflateShufflesAndDeflatesRowsOfAPlane) {
    const GridGeometry g = manyChunksGeometry();
    const fs::path deflated = mDir / "deflated.h5", plain = mDir / "plain.h5", level6 = mDir / "level6.h5";
    writeFile(deflated, g, {g.vertexBox()}, kDeflate);
    writeFile(plain, g, {g.vertexBox()}, kNone);
    writeFile(level6, g, {g.vertexBox()}, GradientCompression{6});
    expectField(plain, g);
    expectField(level6, g);
    EXPECT_LT(fs::file_size(deflated), fs::file_size(plain) / 2);
    EXPECT_GE(fs::file_size(plain), static_cast<std::uintmax_t>(13 * g.vertexCount()));
    for (const auto& [p, level] : {std::pair{deflated, 1u}, std::pair{level6, 6u}, std::pair{plain, 0u}}) {
        SCOPED_TRACE(p.filename().string());
        H5Id file(H5Fopen(p.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT), H5Fclose);
        std::vector<hsize_t> chunk;
        unsigned stored = 0;
        EXPECT_EQ(filtersOf(file.id, "/gradient", &chunk, &stored),
                  level ? (std::vector<H5Z_filter_t>{H5Z_FILTER_SHUFFLE, H5Z_FILTER_DEFLATE})
                        : std::vector<H5Z_filter_t>{});
        EXPECT_EQ(stored, level);
        EXPECT_EQ(chunk, level ? (std::vector<hsize_t>{1, 108, 301, 3}) : (std::vector<hsize_t>{30, 32, 32, 3}));
        EXPECT_EQ(filtersOf(file.id, "/reliable", &chunk),
                  level ? std::vector<H5Z_filter_t>{H5Z_FILTER_DEFLATE} : std::vector<H5Z_filter_t>{});
        EXPECT_EQ(chunk, level ? (std::vector<hsize_t>{1, 108, 301}) : (std::vector<hsize_t>{30, 32, 32}));
    }
}

TEST_F(GradientH5Test, ChunksThatDoNotShrinkAreStoredWithDeflateSkipped) {
    // Uniformly random marks do not compress: each chunk of /reliable is stored as it is
    // with deflate's bit set in its filter mask, and still reads back. (Random gradients,
    // finite, read back too.)
    GridGeometry g;
    g.dims = {64, 64, 3};
    const auto n = static_cast<std::size_t>(g.vertexCount());
    std::vector<float> grad(3 * n);
    std::vector<std::uint8_t> rel(n);
    std::uint64_t state = 0x9E3779B97F4A7C15ull;
    const auto next = [&state] {
        state = state * 6364136223846793005ull + 1442695040888963407ull;
        return static_cast<std::uint32_t>(state >> 32);
    };
    for (float& v : grad) {
        const std::uint32_t bits = next() & ~0x40000000u;  // exponent below 128: finite
        std::memcpy(&v, &bits, sizeof v);
    }
    for (std::uint8_t& m : rel) m = static_cast<std::uint8_t>(next() >> 24);
    const fs::path p = mDir / "random.h5";
    {
        GradientH5Writer w(p, g, kDeflate);
        w.writeBox(g.vertexBox(), grad.data(), rel.data());
        w.close();
    }
    const auto got = readGradientH5(p);
    EXPECT_TRUE(got.gradient == grad);
    EXPECT_TRUE(got.reliable == rel);
    H5Id file(H5Fopen(p.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT), H5Fclose);
    H5Id ds(H5Dopen2(file.id, "/reliable", H5P_DEFAULT), H5Dclose);
    const hsize_t offset[3] = {1, 0, 0};
    std::uint32_t mask = 0;
    hsize_t bytes = 0;
    ASSERT_GE(H5Dget_chunk_storage_size(ds.id, offset, &bytes), 0);
    ASSERT_EQ(bytes, 64 * 64u);
    std::vector<std::uint8_t> raw(bytes);
    ASSERT_GE(H5Dread_chunk(ds.id, H5P_DEFAULT, offset, &mask, raw.data()), 0);
    EXPECT_EQ(mask, 1u) << "deflate was not skipped";
    EXPECT_TRUE(std::equal(raw.begin(), raw.end(), rel.begin() + 64 * 64));
}

TEST_F(GradientH5Test, CompressedBoxesBelowTheStoredPlanesAreRejected) {
    const GridGeometry g = testGeometry();
    GradientH5Writer w(mDir / "order.h5", g, kDeflate);
    writeBoxOfField(w, {{0, 0, 0}, {g.dims.x, g.dims.y, 5}});  // stored at once
    expectMessage([&] { writeBoxOfField(w, {{0, 0, 4}, {3, 3, 6}}); }, "order.h5",
                  "below plane 5");
    writeBoxOfField(w, {{0, 0, 5}, {3, 3, 6}});  // fine: waits for close()
    w.close();
    // Uncompressed, any box may come at any time.
    GradientH5Writer plain(mDir / "plain-order.h5", g, kNone);
    writeBoxOfField(plain, {{0, 0, 0}, {g.dims.x, g.dims.y, 5}});
    writeBoxOfField(plain, {{0, 0, 4}, {3, 3, 6}});
    plain.close();
}
