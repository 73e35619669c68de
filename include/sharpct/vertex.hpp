/// @file vertex.hpp
/// @brief Isosurface vertex of one active cube from selected gradients: the SVD solve of
///        Section 5 / Appendix B, with edge/corner classification.
#pragma once

#include "sharpct/grid.hpp"

#include <array>
#include <cstddef>
#include <cstdint>
#include <vector>

namespace sharpct {

/// Number of large singular values of A = M^T M: 3 corner, 2 edge, 1 smooth (Appendix B).
enum class VertexType : std::uint8_t { Smooth = 1, Edge = 2, Corner = 3 };

/// One isosurface vertex, produced for one active cube.
struct IsoVertex {
    Index3 cube;                         ///< the active cube that produced it (min vertex)
    Vec3d positionMm{};                  ///< world position, millimetres
    Vec3d positionGrid{};                ///< same point in grid units (vertex (i,j,k) at (i,j,k))
    std::array<float, 3> direction{};    ///< unit edge direction (u1 x u2, world axes), else 0
    VertexType type = VertexType::Smooth;
    std::uint8_t selectedCount = 0;      ///< gradients used (saturated at 255)
    /// The cube's corners below the isovalue (kBelowIsovalue): bit b for corner
    /// cube + (b & 1, (b >> 1) & 1, b >> 2); the mesh (mesh.hpp) finds its bipolar edges here.
    std::uint8_t belowCorners = 0;
    bool fallback = false;               ///< no gradient, or solution too far: placed at q
    /// Where the mesh (mesh.hpp) puts this cube's vertex (placeForMesh): a sharp positionMm where
    /// that lies in the cube, else a point of the cube's own face. Set where every vertex is placed
    /// (FeatureParams::smoothVertices).
    Vec3d meshPositionMm{};
    VertexType meshType = VertexType::Smooth;  ///< the mesh's type of meshPositionMm
    /// 0: the cube's vertex (vertices.ply's). k >= 1 (FeatureParams::meshComponents): a
    /// record of the mesh alone that follows the cube's vertex, in increasing k: the vertex of
    /// the cube's surface component k (1 to 3), or from detail::kFaceVertexRecord on, of a
    /// segment of a tube face (mesh.hpp). Only cube, belowCorners, selectedCount and the mesh
    /// fields are set (positionMm is meshPositionMm), type is smooth, and vertices.ply, the
    /// counts and sparsification skip it.
    std::uint8_t meshComponent = 0;
    /// The cube edges (bit detail::cubeEdge, mesh.hpp) whose crossings the component (or
    /// segment) of meshPositionMm holds; 0: every bipolar edge (the surface is one component).
    std::uint16_t meshEdges = 0;
    /// The outward unit normal (towards lower values, world frame) of the face meshPositionMm
    /// lies on; zero at a sharp one (meshType edge or corner) or without gradients.
    std::array<float, 3> meshNormal{};

    /// A record of the mesh alone (meshComponent >= 1), not an isosurface vertex of vertices.ply.
    bool meshOnly() const { return meshComponent != 0; }
};

/// A tangent plane h_i = {x : g_i . (x - p_i) + s_i = sigma} (Section 5).
struct PlaneSample {
    Vec3d pointMm;   ///< p_i, in the caller's frame (the solver is translation-invariant)
    Vec3d gradient;  ///< g_i, physical units (non-zero)
    double scalar;   ///< s_i
    double weight = 1.0;  ///< the plane's weight in the least squares (1 in the paper)
};

/// Result of the least-squares solve of Appendix B.
struct VertexSolve {
    Vec3d x{};               ///< solution, same frame as the samples and q
    int largeValues = 0;     ///< singular values of A above eps * sigma_1 (0 when no samples)
    Vec3d singularValues{};  ///< of A = M^T M, decreasing
    Vec3d edgeDirection{};   ///< u1 x u2, unit, when largeValues == 2; else zero
    bool solved = true;      ///< false: settled without the eigensolve (x = q, values zero)
};

/// Solve M x = b in the least-squares sense (Appendix B): rows g_i/|g_i|, right-hand sides
/// (sigma - s_i + g_i . p_i)/|g_i| (derived from the plane definition; the paper's
/// "equivalently" line has a sign slip), A = M^T M, b' = M^T b, singular values of A with
/// sigma_i <= eps * sigma_1 dropped, x = q + V Sigma^+ U^T (b' - A q). So x is the corner for
/// three large values, the point of the edge line nearest q for two, and the point of the plane
/// nearest q for one. With no samples x = q and largeValues = 0. A is symmetric positive
/// semi-definite, so its SVD is its eigendecomposition: cost, one closed-form 3x3 eigensolve.
VertexSolve solveVertex(const PlaneSample* samples, std::size_t count, double isovalue,
                        const Vec3d& q, double eps);

/// The test of solveVertexUnlessSmooth (below) in a form checked plane by plane, before any
/// solve. If every plane's unit normal r has (r.m)^2 >= minCos2 for one unit m, and q lies
/// within maxDistanceMm of every plane, then any nonempty set of them gives one large singular
/// value and |x - q| <= maxDistanceMm / minCos2: with l0 >= m.Am >= minCos2 N and
/// l1 <= N - l0 (N planes), l1 / l0 <= 1 / minCos2 - 1; and b' - Aq = sum r h over the
/// planes' signed distances h from q, so |x - q| <= |b' - Aq| / l0 <= N max|h| / l0. Both are
/// set 1 % inside the limits; `usable` is false where solveVertexUnlessSmooth takes no
/// shortcut either.
struct SmoothCone {
    double minCos2 = 1.0;
    double maxDistanceMm = 0.0;
    bool usable = false;
};
SmoothCone smoothCone(double eps, const Vec3d& reachMm);

/// As solveVertex, for a caller that needs the position of edge and corner vertices only.
/// Where A and b' alone show that the solve gives one large singular value and an x within
/// reachMm[d] of q on every axis d, returns largeValues = 1, solved = false and x = q without
/// the eigensolve. The bounds, for the largest eigenvalue l0 and any m: l0 >= R = m.Am / m.m
/// (Rayleigh), l1 <= trace(A) - l0 (A is semi-definite), |x - q| <= |b' - A q| / l0; they are
/// applied with a 1 % margin, far beyond the eigensolve's error (about 1e-8 trace(A)).
VertexSolve solveVertexUnlessSmooth(const PlaneSample* samples, std::size_t count, double isovalue,
                                    const Vec3d& q, double eps, const Vec3d& reachMm);

/// The mesh's vertex of a cube (mesh.hpp), in the solve's frame (the cube centre at 0).
struct MeshPlacement {
    Vec3d x{};
    VertexType type = VertexType::Smooth;
    Vec3d normal{};  ///< unit, towards lower values, where smooth: IsoVertex::meshNormal
};

/// Where the dual mesh puts a cube's vertex. The selection reaches beyond the cube, so the
/// solve puts the vertices of a band of cubes around a crease on the crease line (or a corner),
/// most of them outside their cubes: on the mesh they would lie along the crease in a zigzag
/// and fold its triangles. As in dual contouring (Ju et al. 2002), a cube's mesh vertex stays
/// in the cube, on the part of the surface that crosses it:
/// - a sharp solve x inside the cube (L-infinity, within halfCubeMm per axis) is kept;
/// - else the cube's own planes (those within ownToleranceMm of the nearest plane's distance to
///   some bipolar-edge crossing of the cube: the faces that cross it) are solved again with
///   eps; a sharp result inside the cube is kept, typed no sharper than `type`;
/// - else q moves onto the plane nearest it, typed smooth, with that plane's normal.
/// A smooth vertex, too, is q moved onto its nearest plane: on a curved surface the solve's
/// least-squares point of the selection's planes lies off it by a few hundredths of a voxel,
/// the nearest tangent plane at q by a few thousandths (bench/README.md). `own`: scratch.
MeshPlacement placeForMesh(const PlaneSample* planes, std::size_t count, double isovalue,
                           const Vec3d& q, const Vec3d* crossings, std::size_t crossingCount,
                           const Vec3d& halfCubeMm, const Vec3d& x, VertexType type,
                           const Vec3d& direction, double eps, double ownToleranceMm,
                           std::vector<PlaneSample>& own);

}  // namespace sharpct
