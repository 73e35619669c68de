/// @file mesh.hpp
/// @brief The sharp-feature-preserving surface mesh: the dual surface on the isosurface
///        vertices (one per active cube), its quads split into triangles along sharp edges,
///        built in one streaming pass over the vertices in cube order.
///
/// Every bipolar grid edge (one endpoint below the isovalue, the other not) is surrounded by
/// four cubes, all active; their vertices of the edge's surface component make one quad. The
/// vertices are the cubes' mesh positions (IsoVertex::meshPositionMm, vertex.hpp placeForMesh):
/// a sharp vertex stays where it lies in its cube, the others lie on their cube's own face (q on
/// its nearest tangent plane), with that face's normal. A quad is split into two triangles along
/// one of its diagonals, by the first of these rules that decides:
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
/// Components: a cube's surface is cut into its marching-cubes patches (surfaceComponents):
/// crossings of its bipolar edges joined by the surface's segments on its faces. A face with four
/// bipolar edges (ambiguous: two diagonal corners below) is decided by the asymptotic decider on
/// its four samples (joinedFaces), which both cubes of the face read alike, so the two agree
/// on its segments. A cube of one component has one mesh vertex, its IsoVertex's; a cube of
/// several has one per component (FeatureParams::meshComponents: its IsoVertex takes the first,
/// mesh-only records follow; each is its crossings' centroid moved onto the nearest plane, but
/// for the one nearest a sharp vertex of the cube, which keeps it), and each quad takes each
/// cube's vertex of the component that holds the quad's edge. Interior ambiguity is not resolved: components are boundary cycles, as in
/// the classic marching-cubes table (two corners on a body diagonal give two).
///
/// Topology: each quad side joins two cubes sharing a face and stands for the surface segment on
/// that face through the quad edge's crossing; the other crossing of that segment makes the one
/// other quad with that side. Each diagonal joins two cubes sharing only the quad's grid edge,
/// and is in that quad alone. So a closed isosurface gives a closed manifold of edges (every edge
/// in exactly two triangles) for any diagonal choice, but for a tube face: an ambiguous face
/// whose two segments lie on one component of each of its cubes (a tube of material, or of
/// space, thinner than a voxel through the face), whose four quads would share one side. There
/// each segment has a vertex of its own (the lower cube's mesh-only record, detail::tubeFace:
/// its two crossings' midpoint moved onto the nearest plane), put between the two cubes in the
/// segment's two quads, which are then fanned from it.
///
/// Streaming: a triangle's vertices are its owner cube's (the cube whose minimum corner is the
/// edge's lower endpoint) and three cubes one step below it in y and/or z, so MeshBuilder keeps
/// the vertices of two planes of cubes. Triangles come out in the order of their owner cube and
/// then, for a cube of several components, the component, then the edge's axis (x, y, z), the
/// same whatever chunks feed it.
#pragma once

#include "sharpct/grid.hpp"
#include "sharpct/vertex.hpp"

#include <array>
#include <cstddef>
#include <cstdint>
#include <vector>

namespace sharpct {

/// One triangle of the mesh: global vertex indices (the records' order, in cube order: the
/// vertices of vertices.ply, each followed by its cube's mesh-only records) and the mesh positions (world mm, IsoVertex::meshPositionMm) of those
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

    /// Adds n vertex records that follow every one added before in cube order (each with its
    /// IsoVertex::belowCorners, meshComponent and meshEdges), and appends the triangles they
    /// complete to `out`. Throws std::logic_error for records out of order or a cube of a
    /// bipolar edge missing (not every active cube's records given).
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
        std::uint16_t edges;  ///< the cube edges its component (or segment) holds (IsoVertex::meshEdges)
        std::int8_t face;     ///< a face vertex's face (the axis across it), else -1
    };
    /// The record of `cube` whose component holds its edge `edge` (detail::cubeEdge).
    const Entry& find(Index3 cube, int edge) const;
    /// The face vertex of `cube` on its face across `axis` whose segment holds `edge`, if any.
    const Entry* findFace(Index3 cube, int edge, int axis) const;
    void advanceCursors(Index key);
    void addQuad(Index3 c, int axis, bool lowBelow, std::vector<MeshTriangle>& out) const;
    static void addPolygon(const std::array<const Entry*, 4>& e, const Entry* const* between, bool reversed,
                           std::vector<MeshTriangle>& out);
    void addOne(const IsoVertex& v, std::vector<MeshTriangle>& out);

    Index3 mCubes;          ///< cubes per axis
    Vec3d mAxis[3];         ///< the world direction of each grid axis (a unit step)
    bool mMirrored;         ///< the world map reverses orientation (negative determinant)
    Index mPlane = -2;      ///< z of mCurrent
    std::vector<Entry> mCurrent, mPrevious;  ///< cube planes mPlane and mPlane - 1
    Index mFaceRecords[2] = {0, 0};          ///< face vertices in each
    Index mLastKey = -1;    ///< key of the last vertex of mCurrent (order check)
    int mLastComponent = 0; ///< its IsoVertex::meshComponent
    /// Where the rows of the quads of the last record start: this plane's and the previous
    /// plane's entries at key - 1, then at key - cubes.x - 1 (advanceCursors).
    std::array<std::size_t, 4> mCursor{};
    std::uint64_t mCount = 0;
};

/// The whole mesh of a vertex set (every active cube's vertex, cube order): its triangles.
std::vector<MeshTriangle> buildMesh(const std::vector<IsoVertex>& vertices,
                                    const GridGeometry& geometry);

namespace detail {

/// The 12 edges of a cube as pairs of its corners (corner bit 0 = x, bit 1 = y, bit 2 = z):
/// edge 4 a + k runs along axis a from the corner whose other two bits, the lower axis first,
/// make k (cubeEdge).
constexpr int kCubeEdgeCorners[12][2] = {{0, 1}, {2, 3}, {4, 5}, {6, 7}, {0, 2}, {1, 3},
                                         {4, 6}, {5, 7}, {0, 4}, {1, 5}, {2, 6}, {3, 7}};

/// The edge (kCubeEdgeCorners' index) along `axis` from `corner` (its bit `axis` clear).
constexpr int cubeEdge(int axis, unsigned corner) {
    const int lo = axis == 0 ? 1 : 0, hi = axis == 2 ? 1 : 2;
    return 4 * axis + static_cast<int>((corner >> lo) & 1u) + 2 * static_cast<int>((corner >> hi) & 1u);
}

/// The faces (bit 2 a + s: the face of corners with bit a equal to s) of a cube, its corners'
/// values `value` (corner order as kCubeEdgeCorners), that are ambiguous — two diagonal corners
/// below the isovalue, the other two not — and whose below corners are joined through the
/// face: the asymptotic decider, the bilinear interpolant's saddle value below the isovalue.
/// It reads the face's four samples alone, in the grid's order, so both cubes of a face decide
/// it alike.
unsigned joinedFaces(const double* value, double isovalue);

/// The components of a cube's surface (its marching-cubes patches, the face rule `joined` as
/// joinedFaces gives it): the bipolar edges' crossings, joined where a segment of the surface
/// on a face runs between them. `edges[i]`: component i's edges (bit cubeEdge), in the order of
/// their lowest edge. Returns the count (1 to 4; 0 for a cube without bipolar edge). Only
/// boundary cycles are told apart: a cube whose below corners meet across its interior alone
/// (a body diagonal) has a component at each.
int surfaceComponents(unsigned belowCorners, unsigned joined, std::array<std::uint16_t, 4>& edges);

/// IsoVertex::meshComponent of a cube's first face vertex (mesh.hpp: a tube face's segment):
/// its components come before, numbered from 0.
inline constexpr std::uint8_t kFaceVertexRecord = 4;

/// The ambiguous faces of a cube of these below corners (bits as joinedFaces').
unsigned ambiguousFaces(unsigned belowCorners);

/// Whether the face 2 axis + 1 (the upper along `axis`) of a cube, its corners' values
/// `value`, is a tube face: ambiguous, with its two surface segments on one component of the
/// cube and on one of the cube beyond it, whose corners' values are `next`. `segments`: each
/// segment's two edges (this cube's).
bool tubeFace(const double* value, const double* next, double isovalue, int axis,
              std::array<std::uint16_t, 2>& segments);

/// The axis across the face of a segment's two edges (IsoVertex::meshEdges of a face vertex).
int segmentFaceAxis(unsigned edges);

/// The diagonal of the quad q (four world positions in cyclic order; sharp: edge or corner
/// vertex; normal: each vertex's outward face normal, zero where it has none) that MeshBuilder
/// splits it along: 0 for q0-q2, 1 for q1-q3 (mesh.hpp's rule); `facing`: the world direction
/// of its grid edge, towards the endpoint below the isovalue.
int splitDiagonal(const std::array<Vec3d, 4>& q, const std::array<bool, 4>& sharp,
                  const std::array<Vec3d, 4>& normal, const Vec3d& facing);
}  // namespace detail

}  // namespace sharpct
