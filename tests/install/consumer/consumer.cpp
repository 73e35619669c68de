// A user's program against the installed package: the corners of an axis-aligned cube,
// f = max |p - c| (L-infinity distance to its centre), isosurface f = a.
#include <sharpct/gradient.hpp>
#include <sharpct/pipeline.hpp>

#include <cmath>
#include <cstdio>

int main() {
    using namespace sharpct;
    const Vec3d centre{20.3, 19.7, 20.1};
    const double a = 10.4;
    GridGeometry geom;
    geom.dims = {41, 41, 41};
    Volume volume(geom, ScalarType::Float32);
    float* f = volume.data<float>();
    for (Index z = 0; z < 41; ++z)
        for (Index y = 0; y < 41; ++y)
            for (Index x = 0; x < 41; ++x)
                f[geom.linearVertex({x, y, z})] = static_cast<float>(
                    std::max({std::abs(x - centre[0]), std::abs(y - centre[1]), std::abs(z - centre[2])}));
    Parameters params;
    params.smoothSigmaVoxels = {0.0, 0.0, 0.0};
    params.isovalue = a;
    params.minGradient = defaultMinGradient(0.0, 30.0, geom);
    const RunResult r = runInCore(volume, params);
    int corners = 0;
    double worst = 0.0;
    for (const IsoVertex& v : r.features) {
        if (v.type != VertexType::Corner) continue;
        ++corners;
        for (int d = 0; d < 3; ++d)
            worst = std::max(worst, std::abs(std::abs(v.positionMm[d] - centre[d]) - a));
    }
    std::printf("consumer: %d corners, farthest %.2g mm from a true corner\n", corners, worst);
    return corners == 8 && worst < 0.01 ? 0 : 1;
}
