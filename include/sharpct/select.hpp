/// @file select.hpp
/// @brief Gradient selection around an active cube (Section 4).
///
/// For cube c (min vertex c), a vertex w is selected when all hold:
/// 1. w is within L-infinity distance 4 of a vertex of c (the 9x9x9-cube region, vertices
///    c-4 .. c+5 per axis) and has a reliable gradient;
/// 2. w is an endpoint of a bipolar grid edge (kNearIsosurface);
/// 3. the tangent plane at w meets c scaled 1.5x about its centre;
/// 4. w is a vertex of c, or on the boundary of G': the component containing c's vertices of
///    the graph on {unreliable region vertices} + {vertices of c} with grid edges.
/// Cost: a breadth-first search over at most 1000 region vertices; when c's neighbourhood is
/// reliable (the common case) it stops after the cube's 8 vertices and their neighbours, and
/// only those candidates (not the whole region) are tested.
#pragma once

#include "sharpct/brick.hpp"
#include "sharpct/gradient.hpp"

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <tuple>
#include <vector>

namespace sharpct {

/// Parameters of the selection. Defaults are the paper's.
struct SelectParams {
    int regionRadius = 4;    ///< vertices within this L-inf distance of the cube's vertices
    double cubeScale = 1.5;  ///< tangent planes must meet the cube scaled by this factor
};

/// True if cube c has a bipolar edge (some vertex < sigma and some >= sigma).
bool isActiveCube(const GradientField& g, const Index3& cube);

/// Row flags for the selection: rows(0, y, z) = 1 if row (y, z) of `box` holds a vertex that
/// is reliable and near the isosurface (a possible selection). `rows` covers x [0,1), the box's
/// y and z (may be a z-ring). With `rowFlags` (band.hpp), rows without kRowHasNear are skipped.
void candidateRowsInto(const BoxArray<std::uint8_t>& flags, const BoxArray<std::uint8_t>& reliable,
                       const Box& box, BoxArray<std::uint8_t>& rows,
                       const BoxArray<std::uint8_t>* rowFlags = nullptr);

/// Selects gradients for one cube at a time; owns its scratch space (one per thread).
/// Inputs must cover the cube's region (cube grown by regionRadius on the low side and
/// regionRadius+1 on the high side), clipped to the grid.
class GradientSelector {
public:
    /// `candidateRows` (optional, see candidateRowsInto) lets a cube whose region holds no
    /// reliable near-isosurface vertex be rejected from a few row flags.
    GradientSelector(const GradientField& gradients, const BoxArray<std::uint8_t>& reliable,
                     const GridGeometry& geom, const SelectParams& params,
                     const BoxArray<std::uint8_t>* candidateRows = nullptr);

    /// Appends the selected vertices of `cube` to `out` in memory order (z, y, x), given each
    /// vertex's value minus the isovalue via `offsetAt` and its physical gradient (Vec3f) via
    /// `gradientAt`.
    /// With `gradients`, the physical gradient of each selected vertex is appended there too
    /// (aligned with `out`), so the caller need not compute it again.
    template <class OffsetFn, class GradientFn>
    void select(const Index3& cube, OffsetFn&& offsetAt, GradientFn&& gradientAt,
                std::vector<Index3>& out, std::vector<Vec3f>* gradients = nullptr);
    /// As above, with the gradients stored in the field (which must hold them).
    template <class OffsetFn>
    void select(const Index3& cube, OffsetFn&& offsetAt, std::vector<Index3>& out) {
        select(cube, offsetAt, [this](const Index3& w) { return mGradients.gradient(w); }, out);
    }

private:
    /// Sets the region of `cube`; false if no vertex in it is reliable and near the
    /// isosurface, when nothing can be selected and the search is skipped (noisy data).
    bool regionHasCandidate(const Index3& cube);
    /// G' of mCube in mRegion: fills mCandidates.
    void searchComponent();
    /// The fast path of searchComponent (see select.cpp); false: do the full search.
    bool cubeIsEnclosedByReliable();

    const GradientField& mGradients;
    const BoxArray<std::uint8_t>& mReliable;
    const GridGeometry& mGeom;
    SelectParams mParams;
    const BoxArray<std::uint8_t>* mCandidateRows;
    Index3 mCube;
    Box mRegion;
    Index3 mRegionSize;
    // The full search's scratch, over the padded region (see searchComponent).
    enum : std::uint8_t { kUnreliable = 0, kReliable = 1, kOutside = 2 };
    Index mPadded = 0;
    std::vector<std::uint8_t> mState;
    std::vector<std::uint32_t> mInComponent, mOnBoundary;  // stamps: == mStamp means set
    std::uint32_t mStamp = 0;
    std::vector<std::size_t> mQueue;
    std::vector<Index3> mCandidates;
    struct Selected {
        Index3 w;
        Vec3f g;
    };
    std::vector<Selected> mSelected;  // the cube's vertices + G' boundary
};

template <class OffsetFn, class GradientFn>
void GradientSelector::select(const Index3& cube, OffsetFn&& offsetAt, GradientFn&& gradientAt,
                              std::vector<Index3>& out, std::vector<Vec3f>* gradients) {
    if (!regionHasCandidate(cube)) return;
    mCube = cube;
    searchComponent();  // fills mCandidates
    const Vec3d& s = mGeom.spacingMm;
    const double halfWidth = 0.5 * mParams.cubeScale;
    mSelected.clear();
    for (const Index3& w : mCandidates) {
        if (!mReliable(w) || !(mGradients.flags(w) & kNearIsosurface)) continue;
        // Plane g.(x - p_w) + (s_w - sigma) = 0 meets the scaled cube iff its value at the
        // centre is within the plane's support half-width over the box.
        const Vec3f g = gradientAt(w);
        double atCentre = offsetAt(w), support = 0.0;
        for (int d = 0; d < 3; ++d) {
            const double toCentreMm = (static_cast<double>(cube[d] - w[d]) + 0.5) * s[d];
            atCentre += static_cast<double>(g[d]) * toCentreMm;
            support += std::fabs(static_cast<double>(g[d])) * halfWidth * s[d];
        }
        if (std::fabs(atCentre) <= support) mSelected.push_back({w, g});
    }
    // Memory order (z, y, x): sort the few selected rather than scan the whole region.
    std::sort(mSelected.begin(), mSelected.end(), [](const Selected& a, const Selected& b) {
        return std::tie(a.w.z, a.w.y, a.w.x) < std::tie(b.w.z, b.w.y, b.w.x);
    });
    for (const Selected& v : mSelected) {
        out.push_back(v.w);
        if (gradients) gradients->push_back(v.g);
    }
}

}  // namespace sharpct
