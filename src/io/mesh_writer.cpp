#include "sharpct/io/mesh_writer.hpp"

#include "sharpct/detail/bytes.hpp"
#include "sharpct/error.hpp"
#include "sharpct/io/ply.hpp"
#include "sharpct/io/vtp_writer.hpp"

#include "record_file.hpp"

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <limits>
#include <sstream>
#include <system_error>
#include <utility>

namespace sharpct::io {

namespace fs = std::filesystem;
using File = detail::RecordFile;
using detail::putF32;
using detail::putI32;
using detail::putU16;
using detail::putU32;
using detail::putU8;

namespace {

constexpr std::size_t kPlyMeshVertexBytes = 13, kPlyFaceBytes = 13, kStlTriangleBytes = 50;
constexpr std::size_t kStlHeaderBytes = 80;
constexpr std::size_t kVerticesPerBlock = 1024;

std::string countField() { return std::string(static_cast<std::size_t>(kPlyCountDigits), '0'); }

std::string plyHeader(const std::string& comment, long& vertexCountOffset, long& faceCountOffset) {
    std::string h = "ply\nformat binary_little_endian 1.0\n";
    std::istringstream lines(comment);
    for (std::string line; std::getline(lines, line);) {
        if (!line.empty() && line.back() == '\r') line.pop_back();
        h += "comment " + line + "\n";
    }
    h += "element vertex ";
    vertexCountOffset = static_cast<long>(h.size());
    h += countField() + "\nproperty float x\nproperty float y\nproperty float z\nproperty uchar type\n";
    h += "element face ";
    faceCountOffset = static_cast<long>(h.size());
    h += countField() + "\nproperty list uchar int vertex_indices\nend_header\n";
    return h;
}

/// STL's 80 header bytes: the comment's first line, zero padded. A header that starts with
/// "solid" makes some readers take the file for ASCII STL, so such a comment is prefixed.
std::string stlHeader(const std::string& comment) {
    std::string h = comment.substr(0, comment.find('\n'));
    if (h.rfind("solid", 0) == 0) h = "binary " + h;
    h.resize(kStlHeaderBytes, '\0');
    return h;
}

}  // namespace

const char* meshFileName(MeshFormat format) {
    switch (format) {
        case MeshFormat::Stl: return "mesh.stl";
        case MeshFormat::Vtp: return "mesh.vtp";
        case MeshFormat::Ply: break;
    }
    return "mesh.ply";
}

MeshWriter::MeshWriter(const fs::path& path, MeshFormat format, const GridGeometry& geometry,
                       const std::string& comment)
    : mPath(path), mFormat(format), mBuilder(geometry) {
    mPending.reserve(4 * kVerticesPerBlock);  // about two triangles a vertex (one quad), up to six
    if (format == MeshFormat::Vtp) {
        mVtp = std::make_unique<VtpWriter>(path, VtpWriter::Kind::Mesh);
        return;
    }
    mOut = std::make_unique<File>(detail::openForWrite(path, "mesh file"), path, "mesh file");
    if (format == MeshFormat::Ply) {
        mScratch = std::make_unique<File>(detail::openScratch(path.parent_path(), path, "mesh file"), path, "mesh file");
        mOut->put(plyHeader(comment, mVertexCountOffset, mFaceCountOffset));
    } else {
        mOut->put(stlHeader(comment) + std::string(4, '\0'));  // the count, patched at close
    }
}

MeshWriter::~MeshWriter() = default;  // a writer not closed leaves a partial file (OutputSet removes it)

std::uint64_t MeshWriter::vertexCount() const { return mBuilder.vertexCount(); }

void MeshWriter::write(const IsoVertex* vertices, std::size_t n) {
    if (!mOut && !mVtp) throw std::logic_error("MeshWriter::write after close() of '" + mPath.string() + "'");
    // A block of vertices at a time: their triangles stay few (cache-resident, no vector
    // growth into fresh pages however many vertices a chunk brings); the files' order is the
    // same (vertices and triangles go to separate streams).
    for (std::size_t i = 0; i < n; i += kVerticesPerBlock) writeBlock(vertices + i, std::min(kVerticesPerBlock, n - i));
}

void MeshWriter::writeBlock(const IsoVertex* vertices, std::size_t n) {
    mPending.clear();
    mBuilder.add(vertices, n, mPending);
    if (mVtp) {
        mVtp->writePoints(vertices, n);
        mVtp->writeTriangles(mPending.data(), mPending.size());
        mTriangles += mPending.size();
        return;
    }
    if (mFormat == MeshFormat::Ply) writePlyVertices(vertices, n);
    writeTriangles();
}

void MeshWriter::writePlyVertices(const IsoVertex* vertices, std::size_t n) {
    for (std::size_t i = 0; i < n; ++i) {
        const IsoVertex& v = vertices[i];
        unsigned char* p = mOut->reserve(kPlyMeshVertexBytes);
        p = putF32(p, static_cast<float>(v.meshPositionMm[0]));
        p = putF32(p, static_cast<float>(v.meshPositionMm[1]));
        p = putF32(p, static_cast<float>(v.meshPositionMm[2]));
        putU8(p, static_cast<std::uint8_t>(v.meshType));
        mOut->commit(kPlyMeshVertexBytes);
    }
}

void MeshWriter::writeTriangles() {
    if (mFormat == MeshFormat::Ply) {
        if (mBuilder.vertexCount() > static_cast<std::uint64_t>(std::numeric_limits<std::int32_t>::max()))
            throw ValueError("mesh file '" + mPath.string() + "': " + std::to_string(mBuilder.vertexCount()) +
                             " vertices do not fit PLY's int vertex indices");
        for (const MeshTriangle& t : mPending) {
            unsigned char* p = mScratch->reserve(kPlyFaceBytes);
            p = putU8(p, 3);
            for (std::uint64_t v : t.vertex) p = putI32(p, static_cast<std::int32_t>(v));
            mScratch->commit(kPlyFaceBytes);
        }
    } else {
        if (mTriangles + mPending.size() > std::numeric_limits<std::uint32_t>::max())
            throw ValueError("mesh file '" + mPath.string() + "': more than 2^32 - 1 triangles, "
                             "beyond binary STL's count");
        for (const MeshTriangle& t : mPending) {
            const Vec3d& a = t.positionMm[0];
            const Vec3d& b = t.positionMm[1];
            const Vec3d& c = t.positionMm[2];
            const double u[3] = {b[0] - a[0], b[1] - a[1], b[2] - a[2]};
            const double w[3] = {c[0] - a[0], c[1] - a[1], c[2] - a[2]};
            double n[3] = {u[1] * w[2] - u[2] * w[1], u[2] * w[0] - u[0] * w[2], u[0] * w[1] - u[1] * w[0]};
            const double l = std::sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2]);
            for (double& x : n) x = l > 0.0 ? x / l : 0.0;
            unsigned char* p = mOut->reserve(kStlTriangleBytes);
            for (double x : n) p = putF32(p, static_cast<float>(x));
            for (const Vec3d& v : t.positionMm)
                for (double x : v) p = putF32(p, static_cast<float>(x));
            putU16(p, 0);
            mOut->commit(kStlTriangleBytes);
        }
    }
    mTriangles += mPending.size();
}

void MeshWriter::close() {
    if (mVtp) {
        std::unique_ptr<VtpWriter> vtp = std::move(mVtp);
        vtp->close();
        return;
    }
    if (!mOut) return;
    if (mFormat == MeshFormat::Ply) finishPly();
    else finishStl();
    std::unique_ptr<File> out = std::move(mOut);
    mScratch.reset();
    out->close();
}

void MeshWriter::finishPly() {
    mOut->append(*mScratch);
    const auto field = [](std::uint64_t count) {
        std::string digits = std::to_string(count);
        digits.insert(0, static_cast<std::size_t>(kPlyCountDigits) - digits.size(), '0');
        return digits;
    };
    // The vertex count is below 2^31 (the indices' check); up to six triangles a vertex may not fit.
    if (mTriangles > 9'999'999'999ULL)
        throw ValueError("mesh file '" + mPath.string() + "': " + std::to_string(mTriangles) +
                         " triangles do not fit the " + std::to_string(kPlyCountDigits) +
                         "-digit count field");
    const std::string v = field(mBuilder.vertexCount()), f = field(mTriangles);
    mOut->patch(mVertexCountOffset, v.data(), v.size());
    mOut->patch(mFaceCountOffset, f.data(), f.size());
}

void MeshWriter::finishStl() {
    unsigned char count[4];
    putU32(count, static_cast<std::uint32_t>(mTriangles));
    mOut->patch(static_cast<long>(kStlHeaderBytes), count, sizeof count);
}

}  // namespace sharpct::io
