/// @file gradient.hpp
/// @brief Central-difference gradients (eq. 1, Section 3.2) in physical units, their unit
///        directions, and the per-vertex flags later stages need.
///
/// A vertex has a gradient only if it has both neighbours on every axis (grid-boundary vertices
/// never do) and the gradient magnitude is at least `minMagnitude`; otherwise it is undefined:
/// never reliable, never selected. Cost: one pass, 6 reads per vertex.
#pragma once

#include "sharpct/brick.hpp"
#include "sharpct/detail/page_buffer.hpp"
#include "sharpct/grid.hpp"
#include "sharpct/volume.hpp"

#include <array>
#include <cstddef>
#include <cstdint>
#include <vector>

namespace sharpct {

class BandSpans;  // band.hpp

using Vec3f = std::array<float, 3>;

/// Per-vertex flag bits of GradientField::flags.
enum VertexFlag : std::uint8_t {
    kGradientDefined = 1,  ///< central difference exists and |g| >= minMagnitude
    kNearIsosurface = 2,   ///< endpoint of a bipolar grid edge (one end < sigma, other >= sigma)
    kBelowIsovalue = 4,    ///< s_v < sigma
};

/// Unit gradient directions stored a component at a time (structure of arrays): the
/// reliability kernels read them as contiguous floats along x, several vertices per
/// instruction. Same box and ring model as BoxArray, or (bandRing) a ring that keeps only
/// part of each row.
class NormalArray {
public:
    NormalArray() = default;
    explicit NormalArray(const Box& box)
        : mC{BoxArray<float>(box), BoxArray<float>(box), BoxArray<float>(box)} {}
    NormalArray(const Box& box, Index ringPlanes)
        : mC{BoxArray<float>(box, ringPlanes, 0.0f), BoxArray<float>(box, ringPlanes, 0.0f),
             BoxArray<float>(box, ringPlanes, 0.0f)} {}

    /// A z-ring over `box` (whole planes, lo.x = 0) in which each plane keeps the x range of
    /// each row that placePlane() gave it, rows packed one after another. Only what is placed
    /// is ever touched: for a band a fifth of the dense ring's memory, which matters where
    /// first touches are dear. Its storage is cut in blocks of whole rows, reused as planes
    /// leave the ring, so it never needs more than bandRingBytes.
    static NormalArray bandRing(const Box& box, Index ringPlanes);
    /// Upper bound of a band ring's storage.
    static std::uint64_t bandRingBytes(Index nx, Index ny, Index ringPlanes);

    /// Band ring: make plane z (z >= 0, planes placed in increasing order) keep x in
    /// [lo(y), hi(y)) of row y, spanOf(y) giving {lo, hi} (clipped to the row; empty allowed).
    /// Plane z - ringPlanes leaves the ring. Every later read of plane z must stay in these
    /// ranges. The values are stale until written.
    template <class SpanOf>
    void placePlane(Index z, SpanOf&& spanOf) {
        beginPlane(z);
        for (Index y = 0; y < mRing.ny; ++y) {
            const auto [lo, hi] = spanOf(y);
            placeRow(z, y, static_cast<Index>(lo), static_cast<Index>(hi));
        }
    }

    /// Component d at vertex p, and the vertices after it along x (as far as the row keeps).
    float* rowPointer(int d, const Index3& p) {
        if (mRing.banded) {
            const BandRow& r = mRing.rows[bandRow(p)];
            return mRing.storage.data() + r.start + d * r.stride + (p.x - r.lo);
        }
        return mC[d].data() + mC[d].offset(p);
    }
    const float* rowPointer(int d, const Index3& p) const {
        return const_cast<NormalArray*>(this)->rowPointer(d, p);
    }

    /// The dense forms (box, size, offset, component, at, set(i)): not for a band ring.
    const Box& box() const { return mC[0].box(); }
    std::size_t size() const { return mC[0].size(); }
    std::size_t offset(const Index3& p) const { return mC[0].offset(p); }
    /// Component d of every stored vertex; index with offset().
    float* component(int d) { return mC[d].data(); }
    const float* component(int d) const { return mC[d].data(); }

    Vec3f operator()(const Index3& p) const {
        return {*rowPointer(0, p), *rowPointer(1, p), *rowPointer(2, p)};
    }
    Vec3f at(std::size_t i) const { return {mC[0].data()[i], mC[1].data()[i], mC[2].data()[i]}; }
    void set(std::size_t i, const Vec3f& n) {
        for (int d = 0; d < 3; ++d) mC[d].data()[i] = n[static_cast<std::size_t>(d)];
    }
    void set(const Index3& p, const Vec3f& n) {
        for (int d = 0; d < 3; ++d) *rowPointer(d, p) = n[static_cast<std::size_t>(d)];
    }

private:
    /// A row of a band ring: component d of vertex x at storage[start + d * stride + x - lo]
    /// (an offset, not a pointer, so that copies stay right).
    struct BandRow {
        std::size_t start = 0;
        Index lo = 0, stride = 0;
    };
    struct BandRingState {
        bool banded = false;
        Index nx = 0, ny = 0, planes = 0;
        std::size_t blockFloats = 0;              // a block: rows packed, never split
        detail::PageBuffer<float> storage;        // blocks, with a row of slack either side
        std::vector<BandRow> rows;                // planes x ny, by slot
        std::vector<std::vector<std::size_t>> blocksOfSlot;
        std::vector<std::size_t> freeBlocks;      // last freed first: its pages are warm
        std::size_t freshBlock = 0, blockCount = 0;
        std::size_t cursor = 0, blockEnd = 0;     // the current block's free part
    };
    std::size_t bandRow(const Index3& p) const {
        return static_cast<std::size_t>((p.z % mRing.planes) * mRing.ny + p.y);
    }
    void beginPlane(Index z);
    void placeRow(Index z, Index y, Index lo, Index hi);

    BoxArray<float> mC[3];
    BandRingState mRing;
};

/// Result of the gradient stage on a box.
struct GradientField {
    BoxArray<Vec3f> gradient;     ///< physical units (value per mm); zero where no central
                                  ///< difference. Optional: empty where a stage recomputes it
                                  ///< (physicalGradient) instead of keeping it
    NormalArray normal;           ///< unit direction of gradient; only meaningful where
                                  ///< kGradientDefined (zero in a fresh array, stale in a ring)
    BoxArray<std::uint8_t> flags; ///< VertexFlag bits

    const Box& box() const { return flags.box(); }
    bool defined(const Index3& p) const { return flags(p) & kGradientDefined; }
};

/// Central difference at vertex p (must have both neighbours on each axis), physical units.
template <class T>
inline Vec3d centralDifference(const BoxView<T>& s, const GridGeometry& geom, const Index3& p) {
    Vec3d g{};
    for (int d = 0; d < 3; ++d) {
        Index3 a = p, b = p;
        a[d] += 1;
        b[d] -= 1;
        g[d] = (static_cast<double>(s(a)) - static_cast<double>(s(b))) / (2.0 * geom.spacingMm[d]);
    }
    return g;
}

/// The stored form of the central difference at p: float32, zero on the grid boundary (where
/// no central difference exists). Stages that do not keep gradients recompute them with this.
template <class T>
inline Vec3f physicalGradient(const BoxView<T>& s, const GridGeometry& geom, const Index3& p) {
    for (int d = 0; d < 3; ++d)
        if (p[d] <= 0 || p[d] >= geom.dims[d] - 1) return Vec3f{};
    // centralDifference's expressions, with the x and y neighbours found by stride (they
    // share p's plane, also in a ring).
    const T* c = s.data() + s.offset(p);
    const Index sx = s.box().size().x;
    const T* zm = s.data() + s.offset({p.x, p.y, p.z - 1});
    const T* zp = s.data() + s.offset({p.x, p.y, p.z + 1});
    const double g0 = (static_cast<double>(c[1]) - static_cast<double>(c[-1])) / (2.0 * geom.spacingMm[0]);
    const double g1 = (static_cast<double>(c[sx]) - static_cast<double>(c[-sx])) / (2.0 * geom.spacingMm[1]);
    const double g2 = (static_cast<double>(*zp) - static_cast<double>(*zm)) / (2.0 * geom.spacingMm[2]);
    return {static_cast<float>(g0), static_cast<float>(g1), static_cast<float>(g2)};
}

/// Compute the gradient stage on `outBox` (global vertex indices, inside the grid) into `out`,
/// whose arrays must cover outBox. `scalars` must cover outBox grown by one voxel, clipped to
/// the grid. Supported T: uint8, int8, uint16, int16, uint32, int32, float, double.
template <class T>
void computeGradientsInto(const BoxView<T>& scalars, const GridGeometry& geom, const Box& outBox,
                          double isovalue, double minMagnitude, GradientField& out);

/// The second half of the gradient stage: unit normals (and physical gradients, if
/// `out.gradient` is allocated) on `box`, setting kGradientDefined in flags that classifyInto
/// (band.hpp) wrote before. With a band (band.hpp), only the vertices of each row's span for
/// `radius` get a normal; the others stay undefined. Cost: 6 reads per computed vertex.
template <class T>
void computeNormalsInto(const BoxView<T>& scalars, const GridGeometry& geom, const Box& box,
                        double minMagnitude, const BandSpans* band, int radius,
                        GradientField& out);

/// Central differences only (physical units, zero on the grid boundary) on `box`: the
/// single-pass throughput baseline, and the values physicalGradient() recomputes.
template <class T>
void centralDifferencesInto(const BoxView<T>& scalars, const GridGeometry& geom, const Box& box,
                            BoxArray<Vec3f>& out);

/// As computeGradientsInto, returning a field that covers exactly outBox.
template <class T>
GradientField computeGradients(const BoxView<T>& scalars, const GridGeometry& geom,
                               const Box& outBox, double isovalue, double minMagnitude);

/// A gradient field (gradients, normals, flags) over `box`.
GradientField makeGradientField(const Box& box);

/// Type-dispatching entry for an in-memory volume (one brick covering the grid).
GradientField computeGradients(const Volume& volume, const Box& outBox, double isovalue,
                               double minMagnitude);

/// Default minimum gradient magnitude: 1e-3 of a full-range step over one (largest) voxel
/// spacing, (max - min) / max(spacing) * 1e-3. It rejects flat or clamped regions
/// whatever the data's units (unit-scale synthetic fields, uint16 CT), while any real
/// material boundary, even one blurred over several voxels, is far above it. Runs take min
/// and max from a fixed sample of planes (stats.hpp, sampledValueRange).
double defaultMinGradient(double minValue, double maxValue, const GridGeometry& geom);

}  // namespace sharpct
