/// @file mesh.hpp
/// @brief The sharp-feature-preserving surface mesh: the dual surface on the isosurface
///        vertices (one per active cube), its quads split into triangles along sharp edges,
///        built in one streaming pass over the vertices in cube order.
///
/// Every bipolar grid edge (one endpoint below the isovalue, the other not) is surrounded by
/// four cubes, all active; their four vertices make one quad. The vertices are the cubes'
/// mesh positions (IsoVertex::meshPositionMm, vertex.hpp placeForMesh): a sharp vertex stays
/// where it lies in its cube, the others lie on their cube's own face (q on its nearest
/// tangent plane), with that face's normal. A quad is split into two triangles along one of its diagonals, by the first of these
/// rules that decides:
///
/// - the split whose triangles agree with their vertices' face normals, where the other has a
///   triangle facing against one (cosine <= 0): a quad with a crease along one side and its
///   other two vertices on different faces is twisted across the crease, and only one split
///   puts a triangle on a face the right way up;
/// - the split whose two triangles both face the way the grid edge does (towards its endpoint
///   below the isovalue; the true normal has that sign along a bipolar edge), where only one
///   does;
/// - a diagonal whose two vertices are sharp (edge or corner) while the other two are smooth
///   is a crease crossing the quad: it is kept (the triangles lie on the two faces);
/// - the split without a triangle of three sharp vertices (a sliver along a crease that runs
///   along the quad's sides), where only one has one;
/// - the split whose two triangles fold least against each other (the larger cosine between
///   their normals; a degenerate triangle counts as a fold of 180 degrees): a smooth patch
///   stays flat. Ties take the diagonal from the quad's first vertex.
///
/// Triangles are oriented outward, towards lower values: their normals (counter-clockwise,
/// right-handed in world coordinates) point from the endpoint at or above the isovalue to the
/// one below (kBelowIsovalue, gradient.hpp), i.e. against the gradient. Quads with a cube
/// outside the grid are not made: a surface cut by the grid's boundary has an open boundary
/// there.
///
/// Topology: each quad side joins two cubes sharing a face, and is a side of one quad per
/// bipolar edge of that face (two, or four on an ambiguous face); each diagonal joins two cubes
/// sharing only the quad's grid edge, and is in that quad alone. So a closed isosurface without
/// ambiguous faces gives a closed manifold of edges (every edge in exactly two triangles) for any
/// diagonal choice; an ambiguous face gives four triangles on one edge. A cube whose surface
/// has several sheets has one vertex only, shared by them.
///
/// Streaming: a triangle's vertices are its owner cube's (the cube whose minimum corner is the
/// edge's lower endpoint) and three cubes one step below it in y and/or z, so MeshBuilder keeps
/// the vertices of two planes of cubes. Triangles come out in the order of their owner cube and
/// then the edge's axis (x, y, z), the same whatever chunks feed it.
#pragma once

#include "sharpct/grid.hpp"
#include "sharpct/vertex.hpp"

#include <array>
#include <cstddef>
#include <cstdint>
#include <vector>

namespace sharpct {

/// One triangle of the mesh: global vertex indices (the vertices' order in cube order, as in
/// vertices.ply) and the mesh positions (world mm, IsoVertex::meshPositionMm) of those
/// vertices, counter-clockwise outward.
struct MeshTriangle {
    std::array<std::uint64_t, 3> vertex{};
    std::array<Vec3d, 3> positionMm{};
};

/// Builds the mesh from the isosurface vertices of every active cube, in global cube order
/// (z, y, x), given in any number of pieces. Memory: the vertices of two planes of cubes.
/// Not thread-safe; one serial consumer.
class MeshBuilder {
public:
    /// `geometry`: the grid the vertices were made on (its dims bound the cubes; its world
    /// map's handedness sets the triangles' order).
    explicit MeshBuilder(const GridGeometry& geometry);

    /// Adds n vertices that follow every vertex added before in cube order (each with its
    /// IsoVertex::belowCorners), and appends the triangles they complete to `out`. Throws
    /// std::logic_error for vertices out of cube order or a cube of a bipolar edge missing
    /// (not every active cube's vertex given).
    void add(const IsoVertex* vertices, std::size_t n, std::vector<MeshTriangle>& out);

    /// Vertices added so far (the next one's global index).
    std::uint64_t vertexCount() const { return mCount; }

private:
    struct Entry {
        Index key;             ///< y * cubes.x + x in its plane
        std::uint64_t index;   ///< global vertex index
        Vec3d positionMm;
        Vec3d normal;  ///< IsoVertex::meshNormal
        bool sharp;
    };
    const Entry& find(Index3 cube) const;
    void addOne(const IsoVertex& v, std::vector<MeshTriangle>& out);

    GridGeometry mWorld;    ///< the grid's world map
    Index3 mCubes;          ///< cubes per axis
    bool mMirrored;         ///< the world map reverses orientation (negative determinant)
    Index mPlane = -2;      ///< z of mCurrent
    std::vector<Entry> mCurrent, mPrevious;  ///< cube planes mPlane and mPlane - 1
    Index mLastKey = -1;    ///< key of the last vertex of mCurrent (order check)
    std::uint64_t mCount = 0;
};

/// The whole mesh of a vertex set (every active cube's vertex, cube order): its triangles.
std::vector<MeshTriangle> buildMesh(const std::vector<IsoVertex>& vertices,
                                    const GridGeometry& geometry);

namespace detail {
/// The diagonal of the quad q (four world positions in cyclic order; sharp: edge or corner
/// vertex; normal: each vertex's outward face normal, zero where it has none) that MeshBuilder
/// splits it along: 0 for q0-q2, 1 for q1-q3 (mesh.hpp's rule); `facing`: the world direction
/// of its grid edge, towards the endpoint below the isovalue.
int splitDiagonal(const std::array<Vec3d, 4>& q, const std::array<bool, 4>& sharp,
                  const std::array<Vec3d, 4>& normal, const Vec3d& facing);
}  // namespace detail

}  // namespace sharpct
