// Clipping a line to an axis-aligned box: the one routine the synthetic fields' and the
// phantoms' ground truth both sample their edges with. Private to src/.
#pragma once

#include <Eigen/Core>

#include <algorithm>
#include <cmath>
#include <utility>

namespace sharpct::detail {

/// Narrows [t0, t1] to the parameters t with o + t d inside the box [lo, hi]; false if none.
inline bool clipLineToBox(const Eigen::Vector3d& o, const Eigen::Vector3d& d, const Eigen::Vector3d& lo,
                          const Eigen::Vector3d& hi, double& t0, double& t1) {
    for (int k = 0; k < 3; ++k) {
        if (std::abs(d[k]) < 1e-15) {
            if (o[k] < lo[k] || o[k] > hi[k]) return false;
            continue;
        }
        double a = (lo[k] - o[k]) / d[k], b = (hi[k] - o[k]) / d[k];
        if (a > b) std::swap(a, b);
        t0 = std::max(t0, a);
        t1 = std::min(t1, b);
    }
    return t0 <= t1;
}

}  // namespace sharpct::detail
