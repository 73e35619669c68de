#include "sharpct/io/vtp_writer.hpp"

#include "sharpct/detail/bytes.hpp"

#include "record_file.hpp"

#include <algorithm>
#include <sstream>

namespace sharpct::io {

namespace fs = std::filesystem;
using sharpct::detail::putF32;
using sharpct::detail::putI32;
using sharpct::detail::putU64;
using sharpct::detail::putU8;

namespace {
constexpr const char* kWhat = "VTP file";
}  // namespace

/// One appended array, its values in a scratch file.
struct VtpWriter::Array {
    std::string name, type;
    int components;
    std::unique_ptr<sharpct::detail::RecordFile> data;
};

VtpWriter::VtpWriter(const fs::path& path, Kind kind) : mPath(path), mKind(kind) {
    mOut = std::make_unique<sharpct::detail::RecordFile>(sharpct::detail::openForWrite(path, kWhat), path, kWhat);
    const auto add = [&](const char* name, const char* type, int components) {
        mArrays.push_back({name, type, components,
                           std::make_unique<sharpct::detail::RecordFile>(
                               sharpct::detail::openScratch(path.parent_path(), path, kWhat), path, kWhat)});
    };
    add("type", "UInt8", 1);
    if (kind == Kind::Points) add("direction", "Float32", 3);
    add("cube", "Int32", 3);
    if (kind == Kind::Points) add("gradient_count", "UInt8", 1);
    add("Points", "Float32", 3);
    if (kind == Kind::Mesh) add("connectivity", "Int64", 1);
}

VtpWriter::~VtpWriter() = default;  // a writer not closed leaves a partial file (OutputSet removes it)

void VtpWriter::writePoints(const IsoVertex* vertices, std::size_t n) {
    const bool mesh = mKind == Kind::Mesh;
    std::size_t a = 0;
    sharpct::detail::RecordFile& type = *mArrays[a++].data;
    sharpct::detail::RecordFile* direction = mesh ? nullptr : mArrays[a++].data.get();
    sharpct::detail::RecordFile& cube = *mArrays[a++].data;
    sharpct::detail::RecordFile* count = mesh ? nullptr : mArrays[a++].data.get();
    sharpct::detail::RecordFile& points = *mArrays[a++].data;
    for (std::size_t i = 0; i < n; ++i) {
        const IsoVertex& v = vertices[i];
        if (!mesh && v.meshOnly()) continue;
        putU8(type.reserve(1), static_cast<std::uint8_t>(mesh ? v.meshType : v.type));
        type.commit(1);
        if (direction) {
            unsigned char* p = direction->reserve(12);
            for (float x : v.direction) p = putF32(p, x);
            direction->commit(12);
        }
        unsigned char* p = cube.reserve(12);
        for (int d = 0; d < 3; ++d) p = putI32(p, static_cast<std::int32_t>(v.cube[d]));
        cube.commit(12);
        if (count) {
            putU8(count->reserve(1), v.selectedCount);
            count->commit(1);
        }
        const Vec3d& x = mesh ? v.meshPositionMm : v.positionMm;
        p = points.reserve(12);
        for (int d = 0; d < 3; ++d) p = putF32(p, static_cast<float>(x[d]));
        points.commit(12);
        ++mPoints;
    }
}

void VtpWriter::writeTriangles(const MeshTriangle* triangles, std::size_t n) {
    sharpct::detail::RecordFile& connectivity = *mArrays.back().data;
    for (std::size_t i = 0; i < n; ++i) {
        unsigned char* p = connectivity.reserve(24);
        for (std::uint64_t v : triangles[i].vertex) p = putU64(p, v);
        connectivity.commit(24);
    }
    mTriangles += n;
}

void VtpWriter::close() {
    if (!mOut) return;
    const bool mesh = mKind == Kind::Mesh;
    // Generated arrays: the Verts' connectivity 0 .. N-1 (points), and the cells' offsets.
    const std::uint64_t cells = mesh ? mTriangles : mPoints, perCell = mesh ? 3 : 1;
    std::uint64_t offset = 0;
    std::ostringstream xml;
    const auto dataArray = [&](const std::string& name, const std::string& type, int components,
                               std::uint64_t bytes) {
        xml << "        <DataArray type=\"" << type << "\" Name=\"" << name << "\"";
        if (components != 1) xml << " NumberOfComponents=\"" << components << "\"";
        xml << " format=\"appended\" offset=\"" << offset << "\"/>\n";
        offset += 8 + bytes;
    };
    xml << "<?xml version=\"1.0\"?>\n"
        << "<VTKFile type=\"PolyData\" version=\"1.0\" byte_order=\"LittleEndian\" header_type=\"UInt64\">\n"
        << "  <PolyData>\n"
        << "    <Piece NumberOfPoints=\"" << mPoints << "\" NumberOfVerts=\"" << (mesh ? 0 : cells)
        << "\" NumberOfLines=\"0\" NumberOfStrips=\"0\" NumberOfPolys=\"" << (mesh ? cells : 0) << "\">\n"
        << "      <PointData Scalars=\"type\">\n";
    const std::size_t pointArrays = mArrays.size() - (mesh ? 2 : 1);
    for (std::size_t a = 0; a < pointArrays; ++a)
        dataArray(mArrays[a].name, mArrays[a].type, mArrays[a].components, mArrays[a].data->size());
    xml << "      </PointData>\n      <Points>\n";
    dataArray("Points", "Float32", 3, mArrays[pointArrays].data->size());
    xml << "      </Points>\n      <" << (mesh ? "Polys" : "Verts") << ">\n";
    dataArray("connectivity", "Int64", 1, cells * perCell * 8);
    dataArray("offsets", "Int64", 1, cells * 8);
    xml << "      </" << (mesh ? "Polys" : "Verts") << ">\n    </Piece>\n  </PolyData>\n"
        << "  <AppendedData encoding=\"raw\">\n   _";
    mOut->put(xml.str());

    const auto count = [&](std::uint64_t bytes) {
        putU64(mOut->reserve(8), bytes);
        mOut->commit(8);
    };
    for (std::size_t a = 0; a <= pointArrays; ++a) {
        count(mArrays[a].data->size());
        mOut->append(*mArrays[a].data);
    }
    count(cells * perCell * 8);
    if (mesh) {
        mOut->append(*mArrays.back().data);
    } else {
        for (std::uint64_t i = 0; i < cells; ++i) {
            putU64(mOut->reserve(8), i);
            mOut->commit(8);
        }
    }
    count(cells * 8);
    for (std::uint64_t i = 1; i <= cells; ++i) {
        putU64(mOut->reserve(8), i * perCell);
        mOut->commit(8);
    }
    mOut->put(std::string("\n  </AppendedData>\n</VTKFile>\n"));
    std::unique_ptr<sharpct::detail::RecordFile> out = std::move(mOut);
    mArrays.clear();
    out->close();
}

}  // namespace sharpct::io
