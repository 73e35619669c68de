#include "sharpct/select.hpp"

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
                                   const GridGeometry& geom, const SelectParams& params)
    : mGradients(gradients), mReliable(reliable), mGeom(geom), mParams(params) {
    const std::size_t side = static_cast<std::size_t>(2 * params.regionRadius + 2);
    mInComponent.assign(side * side * side, 0);
    mOnBoundary.assign(side * side * side, 0);
}

bool GradientSelector::regionHasCandidate(const Index3& cube) {
    const Index r = mParams.regionRadius;
    mRegion = Box{{cube.x - r, cube.y - r, cube.z - r}, {cube.x + r + 2, cube.y + r + 2, cube.z + r + 2}}
                  .intersect(mGeom.vertexBox());
    mRegionSize = mRegion.size();
    const Index w = mRegionSize.x;
    for (Index z = mRegion.lo.z; z < mRegion.hi.z; ++z)
        for (Index y = mRegion.lo.y; y < mRegion.hi.y; ++y) {
            const std::uint8_t* m = mReliable.data() + mReliable.offset({mRegion.lo.x, y, z});
            const std::uint8_t* f =
                mGradients.flags.data() + mGradients.flags.offset({mRegion.lo.x, y, z});
            bool any = false;
            for (Index i = 0; i < w; ++i) any |= (m[i] != 0) & ((f[i] & kNearIsosurface) != 0);
            if (any) return true;
        }
    return false;
}

void GradientSelector::searchComponent() {
    if (++mStamp == 0) {  // wrapped: clear the stamps once every 2^32 cubes
        std::fill(mInComponent.begin(), mInComponent.end(), 0);
        std::fill(mOnBoundary.begin(), mOnBoundary.end(), 0);
        mStamp = 1;
    }
    mQueue.clear();
    mCandidates.clear();
    const Index3 cube = mCube;
    for (Index dz = 0; dz < 2; ++dz)
        for (Index dy = 0; dy < 2; ++dy)
            for (Index dx = 0; dx < 2; ++dx) {
                const Index3 v{cube.x + dx, cube.y + dy, cube.z + dz};
                mInComponent[local(v)] = mStamp;
                mQueue.push_back(v);
                mCandidates.push_back(local(v));
            }
    // G' grows through unreliable vertices only; reliable vertices it touches are its boundary.
    for (std::size_t head = 0; head < mQueue.size(); ++head) {
        const Index3 u = mQueue[head];
        for (int d = 0; d < 3; ++d) {
            for (int step : {-1, 1}) {
                Index3 w = u;
                w[d] += step;
                if (!mRegion.contains(w)) continue;
                const std::size_t i = local(w);
                if (mInComponent[i] == mStamp) continue;
                if (mReliable(w)) {
                    if (mOnBoundary[i] != mStamp) mCandidates.push_back(i);
                    mOnBoundary[i] = mStamp;
                } else {
                    mInComponent[i] = mStamp;
                    mQueue.push_back(w);
                }
            }
        }
    }
}

}  // namespace sharpct
