// A user's program against the installed package: the corners of an axis-aligned cube,
// f = max |p - c| (L-infinity distance to its centre), isosurface f = a, through the one
// public entry point.
#include <sharpct/sharpct.hpp>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <vector>

int main() {
    const double centre[3] = {20.3, 19.7, 20.1};
    const double a = 10.4;
    const sharpct::Index n = 41;
    std::vector<float> f(static_cast<std::size_t>(n * n * n));
    for (sharpct::Index z = 0; z < n; ++z)
        for (sharpct::Index y = 0; y < n; ++y)
            for (sharpct::Index x = 0; x < n; ++x)
                f[static_cast<std::size_t>(x + n * (y + n * z))] = static_cast<float>(
                    std::max({std::abs(x - centre[0]), std::abs(y - centre[1]), std::abs(z - centre[2])}));
    sharpct::Options options;
    options.isovalue = a;
    const sharpct::Features features = sharpct::findFeatures(sharpct::viewOf(f.data(), {n, n, n}), options);
    int corners = 0;
    double worst = 0.0;
    for (const sharpct::IsoVertex& v : features.features) {
        if (v.type != sharpct::VertexType::Corner) continue;
        ++corners;
        for (int d = 0; d < 3; ++d)
            worst = std::max(worst, std::abs(std::abs(v.positionMm[d] - centre[d]) - a));
    }
    std::printf("consumer: %d corners, farthest %.2g mm from a true corner\n", corners, worst);
    return corners == 8 && worst < 1e-4 ? 0 : 1;
}
