#include "sharpct/io/ply.hpp"

#include "sharpct/error.hpp"

#include <gtest/gtest.h>

#include "support/temp_dir.hpp"

#include <algorithm>
#include <array>
#include <cstdint>
#include <cstring>
#include <fstream>
#include <iterator>
#include <string>
#include <vector>

namespace fs = std::filesystem;
using sharpct::FormatError;
using sharpct::IoError;
using sharpct::IsoVertex;
using sharpct::ValueError;
using sharpct::VertexType;
using sharpct::io::kPlyVertexBytes;
using sharpct::io::PlyPointWriter;
using sharpct::io::readPly;

namespace {

const std::string kHeaderAfterCount =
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

class PlyTest : public sharpct_test::TempDirTest {
protected:
    PlyTest() : TempDirTest("sharpct-ply") {}
};

std::string readBytes(const fs::path& p) {
    std::ifstream in(p, std::ios::binary);
    return {std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
}

void writeBytes(const fs::path& p, const std::string& bytes) {
    std::ofstream out(p, std::ios::binary);
    out << bytes;
}

IsoVertex makeVertex(int n) {
    IsoVertex v;
    v.cube = {n, 2 * n + 1, 3 * n + 2};
    v.positionMm = {0.1 * n - 5.0, 1000.0 + 0.25 * n, -0.003 * n};
    v.type = static_cast<VertexType>(1 + n % 3);
    if (v.type == VertexType::Edge) v.direction = {0.6f, 0.0f, -0.8f};
    v.selectedCount = static_cast<std::uint8_t>(n % 256);
    return v;
}

std::vector<IsoVertex> makeVertices(int n) {
    std::vector<IsoVertex> out;
    for (int i = 0; i < n; ++i) out.push_back(makeVertex(i));
    return out;
}

void expectSameVertex(const IsoVertex& got, const IsoVertex& want, std::size_t i) {
    for (int d = 0; d < 3; ++d) {
        // Positions are stored as float: exactly the float of the written double.
        EXPECT_EQ(got.positionMm[d], static_cast<double>(static_cast<float>(want.positionMm[d])))
            << "vertex " << i << " axis " << d;
        EXPECT_EQ(got.direction[d], want.direction[d]) << "vertex " << i;
    }
    EXPECT_EQ(got.cube, want.cube) << "vertex " << i;
    EXPECT_EQ(got.type, want.type) << "vertex " << i;
    EXPECT_EQ(got.selectedCount, want.selectedCount) << "vertex " << i;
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

}  // namespace

TEST_F(PlyTest, HeaderIsExactlyAsSpecified) {
    const fs::path p = mDir / "a.ply";
    PlyPointWriter w(p, "sharpct 0.1\nisovalue 0.5");
    const auto v = makeVertices(3);
    w.write(v.data(), v.size());
    w.close();
    const std::string expected =
        "ply\n"
        "format binary_little_endian 1.0\n"
        "comment sharpct 0.1\n"
        "comment isovalue 0.5\n"
        "element vertex 0000000003\n" +
        kHeaderAfterCount;
    const std::string bytes = readBytes(p);
    ASSERT_GE(bytes.size(), expected.size());
    EXPECT_EQ(bytes.substr(0, expected.size()), expected);
    EXPECT_EQ(bytes.size(), expected.size() + 3 * kPlyVertexBytes);
}

TEST_F(PlyTest, EmptyCommentGivesNoCommentLineAndZeroVerticesAreValid) {
    const fs::path p = mDir / "empty.ply";
    PlyPointWriter w(p, "");
    w.close();
    EXPECT_EQ(readBytes(p), "ply\nformat binary_little_endian 1.0\nelement vertex 0000000000\n" +
                                kHeaderAfterCount);
    EXPECT_TRUE(readPly(p).empty());
}

TEST_F(PlyTest, RecordLayoutIsPackedLittleEndian) {
    const fs::path p = mDir / "one.ply";
    IsoVertex v;
    v.positionMm = {1.5, -2.0, 3.25};
    v.type = VertexType::Edge;
    v.direction = {0.0f, 1.0f, 0.0f};
    v.cube = {7, 258, 65536};
    v.selectedCount = 9;
    {
        PlyPointWriter w(p, "c");
        w.write(v);
        w.close();
    }
    const std::string bytes = readBytes(p);
    const std::string rec = bytes.substr(bytes.size() - kPlyVertexBytes);
    const auto f32 = [&](std::size_t off) {
        std::uint32_t u = 0;
        for (int b = 0; b < 4; ++b)
            u |= std::uint32_t{static_cast<unsigned char>(rec[off + b])} << (8 * b);
        float f;
        std::memcpy(&f, &u, 4);
        return f;
    };
    const auto i32 = [&](std::size_t off) {
        std::uint32_t u = 0;
        for (int b = 0; b < 4; ++b)
            u |= std::uint32_t{static_cast<unsigned char>(rec[off + b])} << (8 * b);
        return static_cast<std::int32_t>(u);
    };
    EXPECT_EQ(f32(0), 1.5f);
    EXPECT_EQ(f32(4), -2.0f);
    EXPECT_EQ(f32(8), 3.25f);
    EXPECT_EQ(static_cast<unsigned char>(rec[12]), 2u);
    EXPECT_EQ(f32(13), 0.0f);
    EXPECT_EQ(f32(17), 1.0f);
    EXPECT_EQ(f32(21), 0.0f);
    EXPECT_EQ(i32(25), 7);
    EXPECT_EQ(i32(29), 258);
    EXPECT_EQ(i32(33), 65536);
    EXPECT_EQ(static_cast<unsigned char>(rec[37]), 9u);
}

TEST_F(PlyTest, RoundTripPastTheBufferSize) {
    // ~200k vertices span several 1 MiB buffer flushes.
    const auto v = makeVertices(200'003);
    const fs::path p = mDir / "many.ply";
    PlyPointWriter w(p, "many");
    for (std::size_t i = 0; i < v.size();) {
        const std::size_t n = std::min<std::size_t>(1 + i % 977, v.size() - i);
        if (n == 1)
            w.write(v[i]);
        else
            w.write(v.data() + i, n);
        i += n;
    }
    EXPECT_EQ(w.count(), v.size());
    w.close();
    const auto got = readPly(p);
    ASSERT_EQ(got.size(), v.size());
    for (std::size_t i = 0; i < v.size(); ++i) {
        expectSameVertex(got[i], v[i], i);
        if (::testing::Test::HasFailure()) break;
    }
    const std::string bytes = readBytes(p);
    EXPECT_NE(bytes.find("element vertex 0000200003\n"), std::string::npos);
}

TEST_F(PlyTest, SameVerticesGiveSameBytes) {
    const auto v = makeVertices(1000);
    const fs::path a = mDir / "a.ply", b = mDir / "b.ply";
    {
        PlyPointWriter w(a, "same");
        w.write(v.data(), v.size());
        w.close();
    }
    {
        PlyPointWriter w(b, "same");
        for (const IsoVertex& x : v) w.write(x);
        w.close();
    }
    EXPECT_EQ(readBytes(a), readBytes(b));
}

TEST_F(PlyTest, DestructorWithoutCloseStillPatchesTheCount) {
    const fs::path p = mDir / "d.ply";
    const auto v = makeVertices(5);
    {
        PlyPointWriter w(p, "");
        w.write(v.data(), v.size());
    }
    EXPECT_EQ(readPly(p).size(), 5u);
}

TEST_F(PlyTest, MovedWriterKeepsWriting) {
    const fs::path p = mDir / "m.ply";
    const auto v = makeVertices(4);
    PlyPointWriter a(p, "");
    a.write(v[0]);
    PlyPointWriter b(std::move(a));
    b.write(v.data() + 1, 3);
    EXPECT_EQ(b.count(), 4u);
    b.close();
    a.close();  // moved-from: nothing to do
    const auto got = readPly(p);
    ASSERT_EQ(got.size(), 4u);
    for (std::size_t i = 0; i < 4; ++i) expectSameVertex(got[i], v[i], i);
}

TEST_F(PlyTest, WriteAfterCloseIsALogicError) {
    PlyPointWriter w(mDir / "c.ply", "");
    w.close();
    w.close();
    EXPECT_THROW(w.write(makeVertex(1)), std::logic_error);
}

TEST_F(PlyTest, CubeIndexOutsideIntIsAValueErrorAndTheFileStaysConsistent) {
    const fs::path p = mDir / "big.ply";
    PlyPointWriter w(p, "");
    w.write(makeVertex(1));
    IsoVertex bad = makeVertex(2);
    bad.cube.z = sharpct::Index{1} << 40;
    EXPECT_THROW(w.write(bad), ValueError);
    w.write(makeVertex(3));
    w.close();
    EXPECT_EQ(readPly(p).size(), 2u);
}

TEST_F(PlyTest, UncreatableFileIsAnIoErrorNamingIt) {
    const fs::path p = mDir / "no" / "such" / "folder" / "x.ply";
    expectMessage([&] { PlyPointWriter w(p, ""); }, p.string(), "cannot create");
    EXPECT_THROW(PlyPointWriter(p, ""), IoError);
}

TEST_F(PlyTest, ReaderParsesTheHeaderGenerically) {
    // Other property order and types, an extra property, an extra element (with a list)
    // before the vertices: a generic reader must take all of these.
    std::string h =
        "ply\nformat binary_little_endian 1.0\ncomment hand made\n"
        "element meta 1\nproperty list uchar int ids\n"
        "element vertex 2\n"
        "property uchar gradients\nproperty int cube_k\nproperty int cube_j\n"
        "property int cube_i\nproperty double x\nproperty double y\nproperty double z\n"
        "property ushort extra\nproperty uchar type\nproperty float dz\nproperty float dy\n"
        "property float dx\nend_header\n";
    std::string body;
    const auto put = [&](const void* p, std::size_t n) {
        body.append(static_cast<const char*>(p), n);  // the host is little-endian (x86/arm)
    };
    const unsigned char listLen = 2;
    const std::int32_t ids[2] = {10, 20};
    put(&listLen, 1);
    put(ids, 8);
    for (int n = 0; n < 2; ++n) {
        const unsigned char grads = static_cast<unsigned char>(5 + n);
        const std::int32_t ck = 30 + n, cj = 20 + n, ci = 10 + n;
        const double x = 1.0 + n, y = 2.0 + n, z = 3.0 + n;
        const std::uint16_t extra = 999;
        const unsigned char type = 2;
        const float dz = 1.0f, dy = 0.0f, dx = 0.0f;
        put(&grads, 1);
        put(&ck, 4);
        put(&cj, 4);
        put(&ci, 4);
        put(&x, 8);
        put(&y, 8);
        put(&z, 8);
        put(&extra, 2);
        put(&type, 1);
        put(&dz, 4);
        put(&dy, 4);
        put(&dx, 4);
    }
    const fs::path p = mDir / "generic.ply";
    writeBytes(p, h + body);
    const auto got = readPly(p);
    ASSERT_EQ(got.size(), 2u);
    EXPECT_EQ(got[1].positionMm, (sharpct::Vec3d{2.0, 3.0, 4.0}));
    EXPECT_EQ(got[1].cube, (sharpct::Index3{11, 21, 31}));
    EXPECT_EQ(got[1].type, VertexType::Edge);
    EXPECT_EQ(got[1].direction, (std::array<float, 3>{0.0f, 0.0f, 1.0f}));
    EXPECT_EQ(got[1].selectedCount, 6);
}

TEST_F(PlyTest, ReaderErrorsNameTheFileAndTheProblem) {
    const fs::path missing = mDir / "missing.ply";
    expectMessage([&] { readPly(missing); }, missing.string(), "cannot open");
    EXPECT_THROW(readPly(missing), IoError);

    const fs::path ascii = mDir / "ascii.ply";
    writeBytes(ascii, "ply\nformat ascii 1.0\nelement vertex 0\nproperty float x\nend_header\n");
    expectMessage([&] { readPly(ascii); }, ascii.string(), "binary_little_endian");
    EXPECT_THROW(readPly(ascii), FormatError);

    const fs::path notPly = mDir / "not.ply";
    writeBytes(notPly, "hello\n");
    expectMessage([&] { readPly(notPly); }, notPly.string(), "does not start with 'ply'");

    const fs::path noType = mDir / "notype.ply";
    writeBytes(noType,
               "ply\nformat binary_little_endian 1.0\nelement vertex 0\nproperty float x\n"
               "property float y\nproperty float z\nend_header\n");
    expectMessage([&] { readPly(noType); }, noType.string(), "'type'");

    // A valid file cut short, and one with a byte too many.
    const fs::path good = mDir / "good.ply";
    {
        PlyPointWriter w(good, "");
        const auto v = makeVertices(3);
        w.write(v.data(), v.size());
    }
    const std::string bytes = readBytes(good);
    const fs::path cut = mDir / "cut.ply";
    writeBytes(cut, bytes.substr(0, bytes.size() - 5));
    expectMessage([&] { readPly(cut); }, cut.string(), "truncated");
    EXPECT_THROW(readPly(cut), FormatError);
    const fs::path longer = mDir / "long.ply";
    writeBytes(longer, bytes + "x");
    expectMessage([&] { readPly(longer); }, longer.string(), "after the last element");

    // Type outside 1..3: the byte after the 12 position bytes of the first record.
    std::string badType = bytes;
    badType[bytes.size() - 3 * kPlyVertexBytes + 12] = 7;
    const fs::path bt = mDir / "badtype.ply";
    writeBytes(bt, badType);
    expectMessage([&] { readPly(bt); }, bt.string(), "of type 7");
}
