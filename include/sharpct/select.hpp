/// @file select.hpp
/// @brief Gradient selection around an active cube (Section 4).
///
/// For cube c (min vertex c), a vertex w is selected when all hold:
/// 1. w is within L-infinity distance r (default 4) of a vertex of c (the 9x9x9-cube region,
///    vertices c-r .. c+r+1 per axis) and has a reliable gradient;
/// 2. w is an endpoint of a bipolar grid edge (kNearIsosurface);
/// 3. the tangent plane at w meets c scaled 1.5x about its centre;
/// 4. w is a vertex of c, or on the boundary of G': the component containing c's vertices of
///    the graph on {unreliable region vertices} + {vertices of c} with grid edges.
///
/// The final marks are kept as row bitsets (MarkBits), so G' grows a region row (2r+2
/// vertices along x, one machine word) at a time with shifts and masks, and only the rows it
/// reaches are read. Rule 4 then reads: w is in G' dilated by one grid step, and reliable.
/// When the 24 grid neighbours of c's vertices are all reliable (the common case) G' is c's
/// vertices alone, the candidates lie in the 12 rows around the cube, and no search runs.
#pragma once

#include "sharpct/brick.hpp"
#include "sharpct/gradient.hpp"

#include <cmath>
#include <cstddef>
#include <cstdint>
#include <limits>
#include <vector>

namespace sharpct {

/// Parameters of the selection. Defaults are the paper's.
struct SelectParams {
    int regionRadius = 4;    ///< vertices within this L-inf distance of the cube's vertices (<= 16)
    double cubeScale = 1.5;  ///< tangent planes must meet the cube scaled by this factor
    /// G' grows only through unreliable vertices within one grid step of a bipolar-edge
    /// endpoint (beyond the paper): in CT data the gradients away from the surface are noise
    /// and unreliable, and a G' grown through them reaches candidates far along the surface.
    bool componentNearSurface = false;
};

/// True if cube c has a bipolar edge (some vertex < sigma and some >= sigma).
bool isActiveCube(const GradientField& g, const Index3& cube);

/// The final reliable marks as bitsets, one bit a vertex. Row (y, z) holds kPad zero bits,
/// then bit kPad + x for x in [0, nx), then zeros: a region window that starts left of the
/// grid or ends right of it reads zeros there.
struct MarkBits {
    static constexpr Index kPad = 64;
    BoxArray<std::uint64_t> blocked;       ///< G' does not grow here: the mark is set (or,
                                           ///< with componentNearSurface, off the surface)
    BoxArray<std::uint64_t> candidate;     ///< the mark is set and the vertex is near the isosurface
    BoxArray<std::uint64_t> below;         ///< the sample is below the isovalue (kBelowIsovalue)
    BoxArray<std::uint8_t> anyCandidate;   ///< x [0,1): 1 if the row holds a candidate

    MarkBits() = default;
    /// Rows of the grid's y and z; a z-ring of `ringPlanes` planes when > 0.
    explicit MarkBits(const GridGeometry& geom, Index ringPlanes = 0);
    /// Words a row of nx vertices takes (the pads included).
    static Index words(Index nx) { return (kPad + nx + 63) / 64 + 2; }
};

/// The bits of the whole rows of `box` (box.lo.x = 0, box.hi.x = nx) from the flags
/// (kNearIsosurface, kBelowIsovalue) and the marks (non-zero: reliable). With
/// `componentNearSurface` (SelectParams), `flags` must also cover the rows one step beyond
/// the box in y and z (clipped to the grid).
void markBitsInto(const BoxArray<std::uint8_t>& flags, const BoxArray<std::uint8_t>& marks,
                  const Box& box, MarkBits& bits, bool componentNearSurface = false);

/// Selects gradients for one cube at a time; owns its scratch space (one per thread).
/// `bits` must cover the cube's region (cube grown by regionRadius on the low side and
/// regionRadius+1 on the high side), clipped to the grid.
class GradientSelector {
public:
    GradientSelector(const MarkBits& bits, const GridGeometry& geom, const SelectParams& params);

    /// A selected vertex with what the solve needs of it.
    struct Selected {
        Index3 w;
        Vec3f gradient;  ///< physical gradient
        double value;    ///< sample value
    };

    /// What the selection reads of a candidate vertex.
    struct Sample {
        Vec3f gradient;  ///< physical gradient
        double value;    ///< sample value
        double offset;   ///< value minus the isovalue
    };

    /// Appends the selected vertices of `cube` to `out` in memory order (z, y, x). Samples
    /// come a grid row at a time: rowAt(y, z) returns an object whose sample(x) gives the
    /// Sample of vertex (x, y, z) (by value or reference), called for candidates only
    /// (reliable, near the isosurface, and in G' dilated). onSelected(g0, g1, g2, atCentre)
    /// sees each selected vertex's gradient and its plane's value at the cube centre.
    template <class RowFn, class OnSelected>
    void select(const Index3& cube, RowFn&& rowAt, std::vector<Selected>& out,
                OnSelected&& onSelected);
    template <class RowFn>
    void select(const Index3& cube, RowFn&& rowAt, std::vector<Selected>& out) {
        select(cube, rowAt, out, [](double, double, double, double) {});
    }

    /// As above from per-vertex functions offsetAt(w) and gradientAt(w) (tests, tools);
    /// appends the vertices only.
    template <class OffsetFn, class GradientFn>
    void select(const Index3& cube, OffsetFn&& offsetAt, GradientFn&& gradientAt,
                std::vector<Index3>& out) {
        struct Row {
            OffsetFn& offsetAt;
            GradientFn& gradientAt;
            Index y, z;
            Sample sample(Index x) const {  // the value is not kept: only w is returned
                const double offset = offsetAt(Index3{x, y, z});
                return {gradientAt(Index3{x, y, z}), offset, offset};
            }
        };
        mScratch.clear();
        select(cube, [&](Index y, Index z) { return Row{offsetAt, gradientAt, y, z}; }, mScratch);
        for (const Selected& v : mScratch) out.push_back(v.w);
    }

private:
    /// Sets the region of `cube` (origin, x window) and starts a new row of cubes when the
    /// cube's row differs from the last one's.
    void beginCube(const Index3& cube);
    /// New stamp for the per-row state (mLoaded, mQueued), cleared when it wraps.
    void nextStamp();
    /// If the 24 grid neighbours of the cube's vertices are all reliable (or outside the
    /// grid), G' is the cube's vertices: sets mFound for the 12 rows around the cube and
    /// returns true. Otherwise returns false and the search must run.
    bool reliableNeighbourhood();
    /// False if no vertex of the region is a candidate: nothing can be selected, and the
    /// search (which would flood an unreliable region) is skipped. Noisy data hits this often.
    bool regionHasCandidate();
    /// Makes word w of mColumns the or of the candidate bits of the region's rows (MarkBits
    /// layout), once per row of cubes (the rows are the same along it).
    void refreshColumn(Index w);
    /// Grows G' from the cube's vertices; afterwards mFound[i] holds the candidates of region
    /// row i (G' dilated, reliable and near) for every loaded row.
    void growComponent();
    /// growComponent for regions of at most 11 vertices a side, the paper's included: the
    /// whole region as 128-bit planes, filled by word operations rather than a search; false
    /// for larger regions.
    bool growComponentInPlanes();
    /// Region row i = (py, pz): its window of reliable / candidate bits, read once per cube.
    void load(int i);
    /// Where a grid row's bits are. Kept in a slot per (y mod side, z mod side), so that the
    /// next row of cubes, whose region shares all but a row or plane of rows with this one,
    /// finds them again.
    struct RowPointers {
        const std::uint64_t* blocked = nullptr;
        const std::uint64_t* candidate = nullptr;
        bool anyCandidate = false, inGrid = false;
        Index y = std::numeric_limits<Index>::min(), z = 0;  // the grid row held
    };
    /// Region row i's grid row and its slot, set once per row of cubes.
    struct RegionRow {
        Index y = 0, z = 0;
        int slot = 0;
    };
    const RowPointers& rowPointers(int i);
    const std::uint64_t* rowOf(const BoxArray<std::uint64_t>& a, Index y, Index z) const {
        return a.data() + a.offset({0, y, z});
    }
    std::uint64_t window(const std::uint64_t* row) const;

    const MarkBits& mBits;
    const GridGeometry& mGeom;
    SelectParams mParams;
    int mSide = 0;              // region vertices a side: 2r + 2 (<= 34, one word a row)
    Index3 mOrigin;             // region vertex (0, 0, 0): cube - r
    Index mBit0 = 0;            // bit of the region's x = 0 in a MarkBits row
    std::uint64_t mInGridX = 0; // region x bits inside the grid
    // Per region row (py + side * pz), valid when mLoaded[i] == mStamp.
    std::vector<std::uint64_t> mUnreliable, mCandidate, mComponent, mFound;
    std::vector<std::uint32_t> mLoaded, mQueued;
    std::uint32_t mStamp = 0;
    std::vector<int> mQueue, mRows;  // work list; rows loaded, in load order
    int mRowBox[4] = {};             // loaded rows' py min, max, pz min, max
    std::vector<Selected> mScratch;
    std::vector<RowPointers> mRowPointers;  // by slot
    std::vector<RegionRow> mRegionRows;     // by region row, for the row of cubes of
    std::uint32_t mPointerEpoch = 0;        // this epoch:
    Index mPointerY = 0, mPointerZ = 0;     // its region origin
    std::vector<std::uint64_t> mColumns;      // refreshColumn's words, valid where
    std::vector<std::uint32_t> mColumnStamp;  // mColumnStamp == mPointerEpoch
};

namespace detail {
inline int lowestBit(std::uint64_t v) { return __builtin_ctzll(v); }
}  // namespace detail

template <class RowFn, class OnSelected>
void GradientSelector::select(const Index3& cube, RowFn&& rowAt, std::vector<Selected>& out,
                              OnSelected&& onSelected) {
    beginCube(cube);
    if (!reliableNeighbourhood()) {
        if (!regionHasCandidate()) return;
        growComponent();
    }

    const Vec3d& s = mGeom.spacingMm;
    const double halfWidth = 0.5 * mParams.cubeScale;
    // Memory order (z, y, x): rows by (pz, py), then bits low to high, over the box of rows
    // the search loaded (candidates lie in loaded rows only).
    for (int pz = mRowBox[2]; pz <= mRowBox[3]; ++pz)
        for (int py = mRowBox[0]; py <= mRowBox[1]; ++py) {
            const int i = py + mSide * pz;
            if (mLoaded[static_cast<std::size_t>(i)] != mStamp) continue;
            std::uint64_t found = mFound[static_cast<std::size_t>(i)];
            if (!found) continue;
            const Index y = mOrigin.y + py, z = mOrigin.z + pz;
            auto&& row = rowAt(y, z);
            const double toY = (static_cast<double>(cube.y - y) + 0.5) * s[1];
            const double toZ = (static_cast<double>(cube.z - z) + 0.5) * s[2];
            for (; found; found &= found - 1) {
                const Index x = mOrigin.x + detail::lowestBit(found);
                // Plane g.(x - p_w) + (s_w - sigma) = 0 meets the scaled cube iff its value at
                // the centre is within the plane's support half-width over the box.
                const auto& sample = row.sample(x);
                const Vec3f& g = sample.gradient;
                const double toX = (static_cast<double>(cube.x - x) + 0.5) * s[0];
                const double g0 = g[0], g1 = g[1], g2 = g[2];
                double atCentre = sample.offset;
                atCentre += g0 * toX;
                atCentre += g1 * toY;
                atCentre += g2 * toZ;
                double support = std::fabs(g0) * halfWidth * s[0];
                support += std::fabs(g1) * halfWidth * s[1];
                support += std::fabs(g2) * halfWidth * s[2];
                if (std::fabs(atCentre) > support) continue;
                onSelected(g0, g1, g2, atCentre);
                // Field by field: a braced temporary is built on the stack and copied back in
                // wider loads than it was stored with, which stalls.
                Selected& o = out.emplace_back();
                o.w = {x, y, z};
                o.gradient = g;
                o.value = sample.value;
            }
        }
}

}  // namespace sharpct
