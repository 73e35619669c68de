/// @file band.hpp
/// @brief The band around the isosurface: the vertices that can influence an active cube (the
///        dependency cone of the feature stage), so that the gradient and reliability stages
///        skip every other vertex and still give identical features.
///
/// Let S be the endpoints of bipolar grid edges (kNearIsosurface) and d(v) the L-infinity
/// distance, in vertices, from v to S. A cube is active exactly when its vertices meet S, and
/// the feature stage reads final marks, normals and flags only in the cube's region, vertices
/// c-r .. c+r+1 (r = regionRadius): every one has d <= r+1. EXTENDRELIABLE iteration i reads the
/// previous marks and normals at +-1..3 along the axes, so iteration i is needed where
/// d <= r+1 + 3(n-i) (n iterations), FINDRELIABLE where d <= r+1 + 3n, and normals where
/// d <= r+4 + 3n.
///
/// A stage is needed only within its radius, but computing it at more vertices changes nothing
/// that is read: by induction over the stages, a stage's values within its radius depend only
/// on values within the previous stage's radius. So the band is kept as row spans: for each
/// row and radius, the x range from the row's first to its last vertex within that distance
/// (the hull of the row's part of the band). Stages run on whole spans with the row kernels,
/// and write 0 (not reliable, no normal) outside them; inside a span, vertices beyond the
/// radius get values that nothing reads.
///
/// The spans are separable: the hull of {x : d <= R} in row (y, z) is the hull of the x of S
/// in the rows (y', z') with |y - y'| <= R, |z - z'| <= R, widened by R. Per plane, the
/// rows' hulls over y +- R (planeSpansInto); then over z +- R, widened (bandSpansInto): the
/// streaming engine runs them as two stages.
#pragma once

#include "sharpct/brick.hpp"
#include "sharpct/gradient.hpp"

#include <cstdint>
#include <vector>

namespace sharpct {

/// The distances within which each stage is needed (see the file comment).
struct BandRadii {
    int feature = 5;       ///< final marks: regionRadius + 1
    int findReliable = 11; ///< FINDRELIABLE marks
    int normals = 14;      ///< unit gradients (and the gradient-defined flag)
    int extendIterations = 2;

    BandRadii(int regionRadius, int extendIterations);
    /// Radius of EXTENDRELIABLE iteration i (1-based); the last one is `feature`.
    int extend(int i) const { return feature + 3 * (extendIterations - i); }
    /// The largest distance any stage asks for.
    int cap() const { return normals; }
    /// Every radius a stage asks for, ascending, each once: the band's levels.
    std::vector<int> levels() const;
};

/// The x range [lo, hi) of a grid row; empty when lo >= hi.
struct RowSpan {
    std::int32_t lo = 0, hi = 0;
    bool empty() const { return lo >= hi; }
};

/// Row spans for a few radii (levels): span(level, y, z) for every row of the grid, or of a
/// z-ring of planes. Holds the band's spans (bandSpansInto) and the in-plane hulls they are
/// made from (planeSpansInto).
class BandSpans {
public:
    BandSpans() = default;
    /// `levels` ascending and distinct, each in [0, 254].
    BandSpans(const GridGeometry& geom, std::vector<int> levels, Index ringPlanes = 0);

    const std::vector<int>& levels() const { return mLevels; }
    /// Index of `radius` among the levels (it must be one).
    int level(int radius) const;
    RowSpan& span(int level, Index y, Index z) { return mSpans({level, y, z}); }
    const RowSpan& span(int level, Index y, Index z) const { return mSpans({level, y, z}); }
    /// Bytes per plane of rows.
    static std::uint64_t planeBytes(Index ny, std::size_t levels) {
        return static_cast<std::uint64_t>(ny) * levels * sizeof(RowSpan);
    }

private:
    std::vector<int> mLevels;
    BoxArray<RowSpan> mSpans;  // x: the level
};

/// Flags kBelowIsovalue and kNearIsosurface of every vertex in `box` (kGradientDefined cleared).
/// `scalars` must cover box grown by one voxel, clipped to the grid.
template <class T>
void classifyInto(const BoxView<T>& scalars, const GridGeometry& geom, const Box& box,
                  double isovalue, BoxArray<std::uint8_t>& flags);

/// Bits of the per-row flags planeSpansInto writes.
enum RowFlag : std::uint8_t {
    kRowHasNear = 2,  ///< the row holds a vertex of S (else per-row counts of S skip it)
};

/// In-plane hulls of plane z, for each level R of `out`: span(R, y, z) is the hull of the x of
/// S in rows y-R .. y+R of the plane (not widened). `flags` must hold the whole plane;
/// rowNear(0, y, z) gets the RowFlag bits of row y.
void planeSpansInto(const BoxArray<std::uint8_t>& flags, const GridGeometry& geom, Index z,
                    BandSpans& out, BoxArray<std::uint8_t>& rowNear);

/// The band's spans of plane z, for each level R: the hull of the in-plane hulls of planes
/// z-R .. z+R (clipped to the grid), widened by R and clipped to the row. `planes` and `band`
/// have the same levels.
void bandSpansInto(const BandSpans& planes, const GridGeometry& geom, Index z, BandSpans& band);

/// A per-row flag array (planeSpansInto's RowFlag bits): box x [0,1) y [0,ny) z [0,nz), a
/// z-ring of `ringPlanes` planes when > 0.
BoxArray<std::uint8_t> rowFlagArray(const GridGeometry& geom, Index ringPlanes = 0);

/// The band's spans over the whole grid from whole-grid flags (the in-memory path and tests).
BandSpans computeBand(const BoxArray<std::uint8_t>& flags, const GridGeometry& geom,
                      const std::vector<int>& levels);

}  // namespace sharpct
