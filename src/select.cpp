#include "sharpct/select.hpp"

#include "sharpct/band.hpp"

static_assert(sharpct::kNearIsosurface == 2, "bit 1 read in candidateRowsInto");

#include <algorithm>

namespace sharpct {

bool isActiveCube(const GradientField& g, const Index3& cube) {
    int below = 0;
    for (Index dz = 0; dz < 2; ++dz)
        for (Index dy = 0; dy < 2; ++dy)
            for (Index dx = 0; dx < 2; ++dx)
                below += (g.flags({cube.x + dx, cube.y + dy, cube.z + dz}) & kBelowIsovalue) ? 1 : 0;
    return below != 0 && below != 8;
}

GradientSelector::GradientSelector(const GradientField& gradients,
                                   const BoxArray<std::uint8_t>& reliable,
                                   const GridGeometry& geom, const SelectParams& params,
                                   const BoxArray<std::uint8_t>* candidateRows)
    : mGradients(gradients), mReliable(reliable), mGeom(geom), mParams(params),
      mCandidateRows(candidateRows) {
    // The region (2r+2 vertices a side) plus a one-vertex pad on every side.
    mPadded = 2 * params.regionRadius + 4;
    const std::size_t cells = static_cast<std::size_t>(mPadded * mPadded * mPadded);
    mState.assign(cells, kOutside);
    mInComponent.assign(cells, 0);
    mOnBoundary.assign(cells, 0);
}

namespace {

/// Whether some vertex of the row is reliable (mark 1) and near the isosurface (flag bit 1):
/// an or-reduction of bytes, vectorised.
bool reliableNearInRow(const std::uint8_t* marks, const std::uint8_t* flags, Index n) {
    std::uint8_t any = 0;
    for (Index i = 0; i < n; ++i)
        any = static_cast<std::uint8_t>(any | (marks[i] & (flags[i] >> 1)));
    return (any & 1) != 0;
}

}  // namespace

void candidateRowsInto(const BoxArray<std::uint8_t>& flags, const BoxArray<std::uint8_t>& reliable,
                       const Box& box, BoxArray<std::uint8_t>& rows,
                       const BoxArray<std::uint8_t>* rowFlags) {
    const Index w = box.hi.x - box.lo.x;
    for (Index z = box.lo.z; z < box.hi.z; ++z)
        for (Index y = box.lo.y; y < box.hi.y; ++y) {
            if (rowFlags && !((*rowFlags)({0, y, z}) & kRowHasNear)) {
                rows({0, y, z}) = 0;
                continue;
            }
            const std::uint8_t* f = flags.data() + flags.offset({box.lo.x, y, z});
            const std::uint8_t* m = reliable.data() + reliable.offset({box.lo.x, y, z});
            rows({0, y, z}) = reliableNearInRow(m, f, w) ? 1 : 0;
        }
}

bool GradientSelector::regionHasCandidate(const Index3& cube) {
    const Index r = mParams.regionRadius;
    mRegion = Box{{cube.x - r, cube.y - r, cube.z - r}, {cube.x + r + 2, cube.y + r + 2, cube.z + r + 2}}
                  .intersect(mGeom.vertexBox());
    mRegionSize = mRegion.size();
    const Index w = mRegionSize.x;
    for (Index z = mRegion.lo.z; z < mRegion.hi.z; ++z)
        for (Index y = mRegion.lo.y; y < mRegion.hi.y; ++y) {
            if (mCandidateRows && !(*mCandidateRows)({0, y, z})) continue;
            const std::uint8_t* m = mReliable.data() + mReliable.offset({mRegion.lo.x, y, z});
            const std::uint8_t* f =
                mGradients.flags.data() + mGradients.flags.offset({mRegion.lo.x, y, z});
            if (reliableNearInRow(m, f, w)) return true;
        }
    return false;
}

bool GradientSelector::cubeIsEnclosedByReliable() {
    // The common case: every grid neighbour of the cube (the 3 outside neighbours of each of
    // its 8 vertices, 24 distinct vertices) is reliable. Then the search would stop at once:
    // G' is the cube's vertices and its boundary exactly those neighbours.
    mCandidates.clear();
    const Index3 cube = mCube;
    for (int bits = 0; bits < 8; ++bits) {
        const Index3 v{cube.x + (bits & 1), cube.y + ((bits >> 1) & 1), cube.z + ((bits >> 2) & 1)};
        mCandidates.push_back(v);
        for (int d = 0; d < 3; ++d) {
            Index3 w = v;
            w[d] += ((bits >> d) & 1) ? 1 : -1;
            if (w[d] < 0 || w[d] >= mGeom.dims[d]) continue;
            if (!mReliable(w)) return false;
            mCandidates.push_back(w);
        }
    }
    return true;
}

void GradientSelector::searchComponent() {
    if (cubeIsEnclosedByReliable()) return;
    if (++mStamp == 0) {  // wrapped: clear the stamps once every 2^32 cubes
        std::fill(mInComponent.begin(), mInComponent.end(), 0);
        std::fill(mOnBoundary.begin(), mOnBoundary.end(), 0);
        mStamp = 1;
    }
    // A local copy of the region's marks with a pad of kOutside around it (and wherever the
    // region is clipped by the grid): the search then needs no bounds checks and no ring
    // offsets, one index step per neighbour.
    const Index P = mPadded, r = mParams.regionRadius;
    const Index3 origin{mCube.x - r - 1, mCube.y - r - 1, mCube.z - r - 1};  // local (0,0,0)
    std::fill(mState.begin(), mState.end(), kOutside);
    const Index w = mRegionSize.x;
    for (Index z = mRegion.lo.z; z < mRegion.hi.z; ++z)
        for (Index y = mRegion.lo.y; y < mRegion.hi.y; ++y) {
            const std::uint8_t* m = mReliable.data() + mReliable.offset({mRegion.lo.x, y, z});
            std::uint8_t* out = mState.data() + ((mRegion.lo.x - origin.x) +
                                                 P * ((y - origin.y) + P * (z - origin.z)));
            for (Index i = 0; i < w; ++i) out[i] = m[i] ? kReliable : kUnreliable;
        }
    auto cell = [&](const Index3& v) {
        return static_cast<std::size_t>((v.x - origin.x) + P * ((v.y - origin.y) + P * (v.z - origin.z)));
    };
    const std::ptrdiff_t steps[6] = {-1, 1, -P, P, -P * P, P * P};

    mQueue.clear();
    mCandidates.clear();
    for (int bits = 0; bits < 8; ++bits) {
        const Index3 v{mCube.x + (bits & 1), mCube.y + ((bits >> 1) & 1), mCube.z + ((bits >> 2) & 1)};
        mInComponent[cell(v)] = mStamp;
        mQueue.push_back(cell(v));
        mCandidates.push_back(v);
    }
    // G' grows through unreliable vertices only; reliable vertices it touches are its boundary.
    for (std::size_t head = 0; head < mQueue.size(); ++head) {
        const std::size_t u = mQueue[head];
        for (const std::ptrdiff_t step : steps) {
            const std::size_t i = static_cast<std::size_t>(static_cast<std::ptrdiff_t>(u) + step);
            const std::uint8_t state = mState[i];
            if (state == kOutside || mInComponent[i] == mStamp) continue;
            if (state == kReliable) {
                if (mOnBoundary[i] != mStamp) {
                    mOnBoundary[i] = mStamp;
                    const Index li = static_cast<Index>(i);
                    mCandidates.push_back({origin.x + li % P, origin.y + (li / P) % P,
                                           origin.z + li / (P * P)});
                }
            } else {
                mInComponent[i] = mStamp;
                mQueue.push_back(i);
            }
        }
    }
}

}  // namespace sharpct
