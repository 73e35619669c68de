#include "sharpct/pipeline.hpp"
#include "sharpct/detail/row_scan.hpp"
#include "sharpct/smooth.hpp"

#include <oneapi/tbb/global_control.h>
#include <oneapi/tbb/parallel_for.h>
#include <oneapi/tbb/info.h>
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

Parameters::Parameters() {
    smoothSigmaVoxels = {0.6, 0.6, 0.6};
    resampleZ = true;
    sharpenZSigma = 0.8;
    sharpenZAmount = kSharpenZFromData;
    reliable.model = ReliabilityModel::Curvature;
    reliable.curvatureRadiusVoxels = 10.0;
    reliable.alpha0Deg = 2.0;
    reliable.curvatureSteps = 2;
    reliable.extendIterations = 0;
    features.select.cubeScale = 3.0;
    features.farLimitCubes = 2.0;
    features.planeWeightRadiusVoxels = 1.5;
    features.edgeGapDeg = 15.0;
    features.edgeGapSpreadFactor = 1.0;
    features.edgeTurnRatio = 1.25;
    sparsify.minDistanceVoxels = 0.75;
}

Parameters Parameters::paper() {
    Parameters p;
    p.smoothSigmaVoxels = {0.0, 0.0, 0.0};
    p.sharpenZSigma = p.sharpenZAmount = 0.0;
    p.reliable = ReliableParams{};
    p.features = FeatureParams{};
    p.sparsify = SparsifyParams{};
    return p;
}

static_assert(kNearIsosurface == 2 && kGradientDefined == 1, "the bits detail::countNear reads");

NearIsosurfaceCounts countNearIsosurface(const BoxArray<std::uint8_t>& flags,
                                         const BoxArray<std::uint8_t>& findReliable,
                                         const BoxArray<std::uint8_t>& reliable, const Box& box) {
    NearIsosurfaceCounts c;
    for (Index z = box.lo.z; z < box.hi.z; ++z)
        for (Index y = box.lo.y; y < box.hi.y; ++y) {
            const Index3 row{box.lo.x, y, z};
            const std::uint8_t* f = flags.data() + flags.offset(row);
            const Index w = box.hi.x - box.lo.x;
            const detail::RowNearCounts first =
                detail::countNear(f, findReliable.data() + findReliable.offset(row), w);
            c.vertices += first.near;
            c.gradientsDefined += first.defined;
            c.findReliable += first.marked;
            c.reliable += detail::countNear(f, reliable.data() + reliable.offset(row), w).marked;
        }
    return c;
}

int workerThreads(int requested) {
    const int hardware = std::max(1, tbb::info::default_concurrency());
    return requested > 0 ? std::min(requested, hardware) : hardware;
}

RunResult runInCore(const Volume& input, const Parameters& params) {
    if (input.components() != 1) throw ValueError(input.sourcePath + ": not a scalar volume");
    const SmoothKernel smoothing(params.smoothSigmaVoxels);
    const Volume smoothed = smoothing.active() ? smoothVolume(input, smoothing) : Volume();
    const Volume& volume = smoothing.active() ? smoothed : input;
    const GridGeometry& geom = volume.geometry();
    tbb::task_arena arena(workerThreads(params.threads));
    RunResult r;

    arena.execute([&] {
        const Box all = geom.vertexBox();
        const Index slabThickness = 8;
        const std::vector<Box> slabs = zSlabs(all, slabThickness);

        // The same stage kernels, in the same order, as the streaming engine: classify, band,
        // normals (band-limited), then reliability.
        auto t0 = Clock::now();
        const BandRadii radii(params.features.select.regionRadius, params.reliable.extendIterations);
        r.gradients = makeGradientField(all);
        visitScalarType(volume.scalarType(), [&](auto tag) {
            using T = decltype(tag);
            const BoxView<T> scalars(volume.data<T>(), all);
            tbb::parallel_for(std::size_t(0), slabs.size(), [&](std::size_t i) {
                classifyInto(scalars, geom, slabs[i], params.isovalue, r.gradients.flags);
            });
            return 0;
        });
        r.stageSeconds["classify"] = secondsSince(t0);

        t0 = Clock::now();
        BandSpans bandSpans;
        if (params.bandLimited) bandSpans = computeBand(r.gradients.flags, geom, radii.levels());
        const BandSpans* band = params.bandLimited ? &bandSpans : nullptr;
        r.stageSeconds["band"] = secondsSince(t0);

        t0 = Clock::now();
        visitScalarType(volume.scalarType(), [&](auto tag) {
            using T = decltype(tag);
            const BoxView<T> scalars(volume.data<T>(), all);
            tbb::parallel_for(std::size_t(0), slabs.size(), [&](std::size_t i) {
                computeNormalsInto(scalars, geom, slabs[i], params.minGradient, band, radii.normals,
                                   r.gradients);
            });
            return 0;
        });
        r.stageSeconds["gradient"] = secondsSince(t0);

        t0 = Clock::now();
        r.findReliable = perSlab<std::uint8_t>(slabs, all, [&](const Box& b) {
            BoxArray<std::uint8_t> marks(b, 0);
            findReliableInto(r.gradients, geom, b, params.reliable, ReliabilityTest::FindReliable,
                             marks, band, radii.findReliable);
            return marks;
        });
        r.stageSeconds["reliability"] = secondsSince(t0);

        t0 = Clock::now();
        r.reliable = r.findReliable;
        for (int k = 0; k < params.reliable.extendIterations; ++k) {
            r.reliable = perSlab<std::uint8_t>(slabs, all, [&](const Box& b) {
                BoxArray<std::uint8_t> marks(b, 0);
                extendReliableOnceInto(r.gradients, r.reliable, geom, b, params.reliable, marks,
                                       band, radii.extend(k + 1));
                return marks;
            });
        }
        r.stageSeconds["extend"] = secondsSince(t0);
        r.nearIsosurface = countNearIsosurface(r.gradients.flags, r.findReliable, r.reliable, all);

        t0 = Clock::now();
        const std::vector<Box> cubeSlabs = zSlabs(geom.cubeBox(), slabThickness);
        std::vector<std::vector<IsoVertex>> parts(cubeSlabs.size());
        std::vector<FeatureCounts> counts(cubeSlabs.size());
        MarkBits bits(geom);
        markBitsInto(r.gradients.flags, r.reliable, all, bits, params.features.select.componentNearSurface);
        tbb::parallel_for(std::size_t(0), cubeSlabs.size(), [&](std::size_t i) {
            parts[i] = computeIsoVertices(volume, bits, cubeSlabs[i], params.isovalue,
                                          params.features, counts[i]);
        });
        for (std::size_t i = 0; i < parts.size(); ++i) {
            r.vertices.insert(r.vertices.end(), parts[i].begin(), parts[i].end());
            r.counts += counts[i];
        }
        r.stageSeconds["feature"] = secondsSince(t0);

        t0 = Clock::now();
        r.features = sparsify(r.vertices, params.sparsify, geom.spacingMm);
        r.stageSeconds["sparsify"] = secondsSince(t0);
    });
    return r;
}

}  // namespace sharpct
