/// @file io/vtp_writer.hpp
/// @brief Isosurface vertices and the surface mesh as VTK XML PolyData (.vtp), which ParaView
///        and VTK read as they are: cells to draw and named point arrays.
///
/// The file: `<VTKFile type="PolyData" version="1.0" byte_order="LittleEndian"
/// header_type="UInt64">`, one Piece, every DataArray `format="appended"` into one
/// `<AppendedData encoding="raw">` block (an underscore, then per array a UInt64 byte count and
/// its little-endian values, in the order the XML lists them).
///
/// - Points (features.vtp, vertices.vtp): one vertex cell per point (Verts), point arrays
///   `type` (UInt8: 1 smooth, 2 edge, 3 corner), `direction` (Float32 x3, the edge's unit
///   direction, else 0), `cube` (Int32 x3, the active cube's minimum vertex), `gradient_count`
///   (UInt8, the planes the solve used, saturated at 255); Points are the world positions (mm),
///   as in the PLY files.
/// - Mesh (mesh.vtp): triangle cells (Polys, counter-clockwise outward, as mesh.ply), point
///   arrays `type` (the mesh position's, IsoVertex::meshType) and `cube`; Points the mesh
///   positions (IsoVertex::meshPositionMm).
///
/// Streamed: each array waits in an unnamed scratch file in the output's folder until close()
/// knows the counts. The same inputs give the same bytes, whatever pieces they come in.
#pragma once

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


class VtpWriter {
public:
    enum class Kind { Points, Mesh };

    /// Creates (truncates) the file at path. Throws IoError if it or a scratch file cannot be
    /// created.
    VtpWriter(const std::filesystem::path& path, Kind kind);
    ~VtpWriter();
    VtpWriter(const VtpWriter&) = delete;
    VtpWriter& operator=(const VtpWriter&) = delete;

    /// Appends n points (Points: positionMm; Mesh: meshPositionMm) and their arrays.
    void writePoints(const IsoVertex* vertices, std::size_t n);
    /// Mesh only: appends triangles (global vertex indices).
    void writeTriangles(const MeshTriangle* triangles, std::size_t n);
    /// Writes the XML and the appended arrays and closes the file. Throws IoError naming the
    /// file on failure. Idempotent.
    void close();

private:
    struct Array;
    std::filesystem::path mPath;
    Kind mKind;
    std::unique_ptr<sharpct::detail::RecordFile> mOut;
    std::vector<Array> mArrays;  ///< point arrays, then Points, then (Mesh) the connectivity
    std::uint64_t mPoints = 0, mTriangles = 0;
};

}  // namespace sharpct::io
