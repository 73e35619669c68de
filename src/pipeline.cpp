#include "sharpct/pipeline.hpp"

#include <oneapi/tbb/global_control.h>
#include <oneapi/tbb/parallel_for.h>
#include <oneapi/tbb/task_arena.h>

#include <algorithm>
#include <chrono>
#include <numeric>

namespace sharpct {

namespace {

using Clock = std::chrono::steady_clock;

double secondsSince(Clock::time_point t0) {
    return std::chrono::duration<double>(Clock::now() - t0).count();
}

/// Split [0, n) along z into slabs of `thickness`.
std::vector<Box> zSlabs(const Box& box, Index thickness) {
    std::vector<Box> slabs;
    for (Index z = box.lo.z; z < box.hi.z; z += thickness)
        slabs.push_back({{box.lo.x, box.lo.y, z}, {box.hi.x, box.hi.y, std::min(z + thickness, box.hi.z)}});
    return slabs;
}

/// Run `kernel(slab) -> BoxArray` per slab in parallel and assemble the whole-box array.
template <class T, class Kernel>
BoxArray<T> perSlab(const std::vector<Box>& slabs, const Box& all, Kernel&& kernel) {
    BoxArray<T> out(all);
    tbb::parallel_for(std::size_t(0), slabs.size(), [&](std::size_t i) {
        const BoxArray<T> part = kernel(slabs[i]);
        copyBox(part, slabs[i], out);
    });
    return out;
}

}  // namespace

RunResult runInCore(const Volume& volume, const Parameters& params) {
    if (volume.components() != 1) throw ValueError(volume.sourcePath + ": not a scalar volume");
    const GridGeometry& geom = volume.geometry();
    const int threads = params.threads > 0 ? params.threads : tbb::this_task_arena::max_concurrency();
    tbb::task_arena arena(threads);
    RunResult r;

    arena.execute([&] {
        const Box all = geom.vertexBox();
        const Index slabThickness = 8;
        const std::vector<Box> slabs = zSlabs(all, slabThickness);

        auto t0 = Clock::now();
        {
            std::vector<GradientField> parts(slabs.size());
            tbb::parallel_for(std::size_t(0), slabs.size(), [&](std::size_t i) {
                parts[i] = computeGradients(volume, slabs[i], params.isovalue, params.minGradient);
            });
            r.gradients = GradientField{BoxArray<Vec3f>(all), BoxArray<Vec3f>(all),
                                        BoxArray<std::uint8_t>(all)};
            for (std::size_t i = 0; i < slabs.size(); ++i) {
                copyBox(parts[i].gradient, slabs[i], r.gradients.gradient);
                copyBox(parts[i].normal, slabs[i], r.gradients.normal);
                copyBox(parts[i].flags, slabs[i], r.gradients.flags);
            }
        }
        r.stageSeconds["gradient"] = secondsSince(t0);

        t0 = Clock::now();
        r.findReliable = perSlab<std::uint8_t>(slabs, all, [&](const Box& b) {
            return findReliable(r.gradients, geom, b, params.reliable);
        });
        r.stageSeconds["reliability"] = secondsSince(t0);

        t0 = Clock::now();
        r.reliable = r.findReliable;
        for (int k = 0; k < params.reliable.extendIterations; ++k) {
            r.reliable = perSlab<std::uint8_t>(slabs, all, [&](const Box& b) {
                return extendReliableOnce(r.gradients, r.reliable, geom, b, params.reliable);
            });
        }
        r.stageSeconds["extend"] = secondsSince(t0);
        auto countMarks = [](const BoxArray<std::uint8_t>& m) {
            return static_cast<Index>(std::count(m.data(), m.data() + m.size(), 1));
        };
        r.findReliableCount = countMarks(r.findReliable);
        r.reliableCount = countMarks(r.reliable);

        t0 = Clock::now();
        const std::vector<Box> cubeSlabs = zSlabs(geom.cubeBox(), slabThickness);
        std::vector<std::vector<IsoVertex>> parts(cubeSlabs.size());
        std::vector<FeatureCounts> counts(cubeSlabs.size());
        tbb::parallel_for(std::size_t(0), cubeSlabs.size(), [&](std::size_t i) {
            parts[i] = computeIsoVertices(volume, r.gradients, r.reliable, cubeSlabs[i],
                                          params.isovalue, params.features, counts[i]);
        });
        for (std::size_t i = 0; i < parts.size(); ++i) {
            r.vertices.insert(r.vertices.end(), parts[i].begin(), parts[i].end());
            r.counts += counts[i];
        }
        r.stageSeconds["feature"] = secondsSince(t0);

        t0 = Clock::now();
        r.features = sparsify(r.vertices, params.sparsify);
        r.stageSeconds["sparsify"] = secondsSince(t0);
    });
    return r;
}

}  // namespace sharpct
