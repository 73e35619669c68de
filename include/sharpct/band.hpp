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
/// d <= r+4 + 3n. Outside its radius a stage writes 0 (not reliable, no normal): no stage that
/// needs the value reads it there.
///
/// d is computed separably (max of per-axis offsets is min-max separable): within each plane
/// (x, then y), then across planes (z), capped at `cap` (values above the cap store cap+1).
/// The in-plane pass needs only its own plane's flags, the z pass the in-plane distances of
/// the `cap` planes on either side: the streaming engine runs them as two stages.
#pragma once

#include "sharpct/brick.hpp"
#include "sharpct/gradient.hpp"

#include <cstdint>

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
    /// The largest distance any stage asks for: the cap of the distance transform.
    int cap() const { return normals; }
};

/// Flags kBelowIsovalue and kNearIsosurface of every vertex in `box` (kGradientDefined cleared).
/// `scalars` must cover box grown by one voxel, clipped to the grid.
template <class T>
void classifyInto(const BoxView<T>& scalars, const GridGeometry& geom, const Box& box,
                  double isovalue, BoxArray<std::uint8_t>& flags);

/// Bits of the per-row flags planeDistanceInto writes.
enum RowFlag : std::uint8_t {
    kRowInReach = 1,  ///< some in-plane distance of the row is <= cap (else the z pass skips it)
    kRowHasNear = 2,  ///< the row holds a vertex of S (else per-row counts of S skip it)
};

/// In-plane distance to S (x then y pass) for every vertex of plane z, capped: `flags` and
/// `out` must hold the whole plane. rowNear(0, y, z) gets the RowFlag bits of row y.
void planeDistanceInto(const BoxArray<std::uint8_t>& flags, const GridGeometry& geom, Index z,
                       int cap, BoxArray<std::uint8_t>& out, BoxArray<std::uint8_t>& rowNear);

/// d on `box` from in-plane distances (and their rowNear) covering box's columns over planes
/// z-cap .. z+cap (clipped to the grid).
void bandDistanceInto(const BoxArray<std::uint8_t>& planeDistance,
                      const BoxArray<std::uint8_t>& rowNear, const GridGeometry& geom,
                      const Box& box, int cap, BoxArray<std::uint8_t>& band);

/// A per-row flag array (planeDistanceInto's RowFlag bits): box
/// x [0,1) y [0,ny) z [0,nz), a z-ring of `ringPlanes` planes when > 0.
BoxArray<std::uint8_t> rowFlagArray(const GridGeometry& geom, Index ringPlanes = 0);

/// d over the whole grid from whole-grid flags (the in-memory path and tests).
BoxArray<std::uint8_t> computeBand(const BoxArray<std::uint8_t>& flags, const GridGeometry& geom,
                                   int cap);

}  // namespace sharpct
