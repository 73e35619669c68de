/// @file io/mesh_writer.hpp
/// @brief The surface mesh (mesh.hpp) as binary little-endian PLY, binary STL or VTP, written in one
///        streaming pass over the isosurface vertices in cube order.
///
/// PLY (`mesh.ply`): the header is exactly
/// @code
///     ply
///     format binary_little_endian 1.0
///     comment <one line per line of the writer's comment; none if it is empty>
///     element vertex 0000000042
///     property float x
///     property float y
///     property float z
///     property uchar type
///     element face 0000000080
///     property list uchar int vertex_indices
///     end_header
/// @endcode
/// then 13 bytes per vertex (x, y, z world millimetres and type — 1 smooth, 2 edge, 3 corner —
/// of the mesh position, IsoVertex::meshPositionMm / meshType: vertices.ply's point where it
/// lies in its cube, else on the cube's own face), in cube order — one per vertex record: each
/// vertex of vertices.ply, in its order, followed by its cube's mesh-only records (mesh.hpp) —
/// and 13 bytes per triangle (the count 3, three int vertex indices, counter-clockwise seen from
/// outside, i.e. from the side below the isovalue). The counts are fixed-width zero-padded fields
/// patched at close, as in ply.hpp. The triangles are kept in an unnamed scratch file in the
/// output's folder until close() appends them after the vertices.
///
/// STL (`mesh.stl`): the binary form: an 80-byte header (the comment's first line, zero padded;
/// never starting with "solid"), the uint32 triangle count, then 50 bytes per triangle (unit
/// normal, the three vertices as float32 world millimetres, a zero uint16). Same triangles and
/// order as the PLY.
///
/// VTP (`mesh.vtp`): vtp_writer.hpp's Mesh kind (triangle cells, point arrays type and cube;
/// the comment is not written). Same triangles and order as the PLY.
///
/// Same vertices and comment give the same bytes, whatever pieces they come in.
#pragma once

#include "sharpct/grid.hpp"
#include "sharpct/mesh.hpp"
#include "sharpct/vertex.hpp"

#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <memory>
#include <string>
#include <vector>

namespace sharpct::detail {
class RecordFile;
}

namespace sharpct::io {

class VtpWriter;

enum class MeshFormat { Ply, Stl, Vtp };

/// The output's file name for a format: "mesh.ply", "mesh.stl" or "mesh.vtp".
const char* meshFileName(MeshFormat format);

/// Streams the mesh of isosurface vertices to a file. Not thread-safe: feed it from one
/// serial node. Not copyable.
class MeshWriter {
public:
    /// Creates (truncates) the file at path and writes its header; `geometry` is the grid the
    /// vertices were made on (MeshBuilder). Throws IoError if the file cannot be created.
    MeshWriter(const std::filesystem::path& path, MeshFormat format, const GridGeometry& geometry,
               const std::string& comment);
    ~MeshWriter();
    MeshWriter(const MeshWriter&) = delete;
    MeshWriter& operator=(const MeshWriter&) = delete;

    /// Appends n vertices (every active cube's, following the earlier ones in cube order) and
    /// the triangles they complete. Throws IoError on a write failure, ValueError when a
    /// vertex index no longer fits PLY's int or a triangle count STL's uint32.
    void write(const IsoVertex* vertices, std::size_t n);
    /// Appends the triangles, patches the counts and closes the file. Throws IoError naming the
    /// file on failure. Idempotent.
    void close();

    std::uint64_t vertexCount() const;
    std::uint64_t triangleCount() const { return mTriangles; }

private:
    using File = detail::RecordFile;
    void writeBlock(const IsoVertex* vertices, std::size_t n);
    void writePlyVertices(const IsoVertex* vertices, std::size_t n);
    void writeTriangles();
    void finishPly();
    void finishStl();

    std::filesystem::path mPath;
    MeshFormat mFormat;
    MeshBuilder mBuilder;
    std::unique_ptr<File> mOut;      ///< the file itself
    std::unique_ptr<File> mScratch;  ///< PLY: the triangles until close()
    std::unique_ptr<VtpWriter> mVtp; ///< VTP: the whole file (vtp_writer.hpp); mOut unused
    std::vector<MeshTriangle> mPending;
    std::uint64_t mTriangles = 0;
    long mVertexCountOffset = 0, mFaceCountOffset = 0;
};

}  // namespace sharpct::io
