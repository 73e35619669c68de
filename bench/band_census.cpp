// How much of the band (band.hpp) the feature stage actually depends on: per L-infinity
// distance d to the bipolar-edge endpoints, the vertices and how many are unreliable after
// FINDRELIABLE and after each EXTEND iteration; then the vertices whose marks a demand-driven
// evaluation would need, against the band and the row spans the stages compute now.
//
//   build/bench/band_census VOLUME ISOVALUE MIN_GRADIENT
//
// Demand, from the selection back: final marks where d <= r+1 (the region of an active cube);
// EXTEND iteration 2 of v reads marks 1 of v and, when v is unreliable, of its axis neighbours
// up to 3 away (an upper bound: it reads the tangent axes only); the same from marks 1 back to
// FINDRELIABLE's marks. Runs the whole method in memory, without the band.
#include "sharpct/band.hpp"
#include "sharpct/job.hpp"
#include "sharpct/pipeline.hpp"
#include "sharpct/reliable.hpp"

#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <exception>
#include <vector>

using namespace sharpct;

namespace {

/// Mark `need` at v and at its axis neighbours up to 3 away.
void markAxisNeighbours(const Index3& v, const Box& grid, BoxArray<std::uint8_t>& need) {
    for (int a = 0; a < 3; ++a)
        for (Index s = -3; s <= 3; ++s) {
            Index3 u = v;
            u[a] += s;
            if (grid.contains(u)) need(u) = 1;
        }
}

/// d, the L-infinity distance to S (kNearIsosurface) capped at cap + 1: the two raster passes
/// of the 26-neighbour chamfer, which are exact for this metric. (The stages keep only the
/// band's row spans, not d.)
BoxArray<std::uint8_t> distanceToS(const BoxArray<std::uint8_t>& flags, const GridGeometry& geom,
                                   int cap) {
    const Box grid = geom.vertexBox();
    const auto far = static_cast<std::uint8_t>(cap + 1);
    BoxArray<std::uint8_t> d(grid, far);
    forEach(grid, [&](const Index3& v) {
        if (flags(v) & kNearIsosurface) d(v) = 0;
    });
    auto pass = [&](int sign) {  // sign +1: neighbours before v in memory order; -1: after
        const Index3 n = geom.dims;
        for (Index k = 0; k < n.z; ++k)
            for (Index j = 0; j < n.y; ++j)
                for (Index i = 0; i < n.x; ++i) {
                    const Index3 v = sign > 0 ? Index3{i, j, k} : Index3{n.x - 1 - i, n.y - 1 - j, n.z - 1 - k};
                    std::uint8_t best = d(v);
                    for (Index dz = -1; dz <= 0; ++dz)
                        for (Index dy = -1; dy <= 1; ++dy)
                            for (Index dx = -1; dx <= 1; ++dx) {
                                if (dz == 0 && (dy > 0 || (dy == 0 && dx >= 0))) continue;
                                const Index3 u{v.x + sign * dx, v.y + sign * dy, v.z + sign * dz};
                                if (!grid.contains(u)) continue;
                                best = std::min<std::uint8_t>(best, static_cast<std::uint8_t>(
                                                                        std::min<int>(d(u) + 1, far)));
                            }
                    d(v) = best;
                }
    };
    pass(1);
    pass(-1);
    return d;
}

}  // namespace

int main(int argc, char** argv) {
    if (argc != 4) {
        std::fprintf(stderr, "usage: band_census VOLUME ISOVALUE MIN_GRADIENT\n");
        return 2;
    }
    try {
        const Volume volume = loadVolume(argv[1]);
        Parameters p;
        p.isovalue = std::atof(argv[2]);
        p.minGradient = std::atof(argv[3]);
        p.bandLimited = false;  // every vertex's marks
        const RunResult r = runInCore(volume, p);
        const GridGeometry& geom = volume.geometry();
        const Box grid = geom.vertexBox();
        const BandRadii radii(p.features.select.regionRadius, p.reliable.extendIterations);
        const BoxArray<std::uint8_t> marks1 =
            extendReliableOnce(r.gradients, r.findReliable, geom, grid, p.reliable);
        const BoxArray<std::uint8_t> d = distanceToS(r.gradients.flags, geom, radii.cap());

        const int rows = radii.cap() + 2;  // the last row: beyond the cap
        std::vector<Index> count(rows), unreliable0(rows), unreliable1(rows), unreliable2(rows);
        forEach(grid, [&](const Index3& v) {
            const int k = d(v);
            ++count[k];
            unreliable0[k] += !r.findReliable(v);
            unreliable1[k] += !marks1(v);
            unreliable2[k] += !r.reliable(v);
        });
        std::printf("%4s %10s %12s %12s %12s\n", "d", "vertices", "unrel FR", "unrel EXT1",
                    "unrel EXT2");
        for (int k = 0; k < rows; ++k)
            std::printf("%3d%s %10ld %12ld %12ld %12ld\n", k, k == rows - 1 ? "+" : " ",
                        long(count[k]), long(unreliable0[k]), long(unreliable1[k]),
                        long(unreliable2[k]));

        BoxArray<std::uint8_t> need1(grid, 0), need0(grid, 0);
        forEach(grid, [&](const Index3& v) {
            if (d(v) > radii.feature) return;
            need1(v) = 1;
            if (!marks1(v)) markAxisNeighbours(v, grid, need1);
        });
        forEach(grid, [&](const Index3& v) {
            if (!need1(v)) return;
            need0(v) = 1;
            if (!r.findReliable(v)) markAxisNeighbours(v, grid, need0);
        });
        Index needed0 = 0, needed1 = 0, band0 = 0, band1 = 0;
        forEach(grid, [&](const Index3& v) {
            needed0 += need0(v);
            needed1 += need1(v);
            band0 += d(v) <= radii.findReliable;
            band1 += d(v) <= radii.extend(1);
        });
        // What the stages compute: the band's row spans (hulls of each row's part of the band).
        const BandSpans spans = computeBand(r.gradients.flags, geom, radii.levels());
        const auto spanned = [&](int radius) {
            Index total = 0;
            const int level = spans.level(radius);
            for (Index z = 0; z < geom.dims.z; ++z)
                for (Index y = 0; y < geom.dims.y; ++y) {
                    const RowSpan& s = spans.span(level, y, z);
                    total += s.empty() ? 0 : s.hi - s.lo;
                }
            return total;
        };
        std::printf("FINDRELIABLE marks: needed at most %ld, d <= %d %ld, computed (spans) %ld\n",
                    long(needed0), radii.findReliable, long(band0), long(spanned(radii.findReliable)));
        std::printf("EXTEND 1 marks:     needed at most %ld, d <= %d %ld, computed (spans) %ld\n",
                    long(needed1), radii.extend(1), long(band1), long(spanned(radii.extend(1))));
    } catch (const std::exception& e) {
        std::fprintf(stderr, "band_census: %s\n", e.what());
        return 2;
    }
    return 0;
}
