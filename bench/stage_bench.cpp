// Per-stage micro-benchmarks on a realistic brick: the paper's Flange at 0.2 x 0.2 x 0.4 mm, a
// 128^3 float volume (the brick every stage sees in-core). Reported as voxels (or cubes) per
// second through Google Benchmark's items/s counter.
#include "sharpct/band.hpp"
#include "sharpct/features.hpp"
#include "sharpct/reliable.hpp"
#include "sharpct/sparsify.hpp"
#include "sharpct/synth.hpp"

#include <benchmark/benchmark.h>

#include <algorithm>

using namespace sharpct;

namespace {

struct Brick {
    SynthField field;
    GradientField gradients;
    ReligradResult marks;
    BandSpans band;
    std::vector<IsoVertex> vertices;

    /// `ctNoise` > 0: the CT-like uint16 form with that much uniform noise (stored units).
    /// `fullSize`: the whole 500 x 500 x 196 flange of the end-to-end case (a), with the
    /// minimum gradient its run uses.
    explicit Brick(double ctNoise = 0.0, bool fullSize = false)
        : field(synthesize([ctNoise, fullSize] {
              SynthSpec s = defaultSynthSpec("flange");
              s.dims = fullSize ? Index3{500, 500, 196} : Index3{128, 128, 128};
              if (ctNoise > 0) {
                  s.type = ScalarType::UInt16;
                  s.noise = ctNoise;
              }
              return s;
          }())) {
        const GridGeometry& g = field.scalar.geometry();
        double minGradient = 1e-3;
        if (fullSize) {  // float samples
            const float* v = field.scalar.data<float>();
            const auto [lo, hi] = std::minmax_element(v, v + g.vertexCount());
            minGradient = defaultMinGradient(*lo, *hi, g);
        }
        gradients = computeGradients(field.scalar, g.vertexBox(), field.isovalue, minGradient);
        marks = religrad(gradients, g, ReliableParams{});
        band = computeBand(gradients.flags, g, BandRadii(4, 2).levels());
        FeatureCounts c;
        vertices = computeIsoVertices(field.scalar, gradients, marks.reliable, g.cubeBox(),
                                      field.isovalue, FeatureParams{}, c);
    }
    Index voxels() const { return field.scalar.geometry().vertexCount(); }
};

const Brick& brick() {
    static const Brick b;
    return b;
}

// Case (a) in memory: its feature stage sees the same planes (1 MB apart) as a run's.
const Brick& flange() {
    static const Brick b(0.0, true);
    return b;
}

// The same brick as CT-like uint16 with +-400 noise, the end-to-end benchmark (b)'s data.
const Brick& noisyBrick() {
    static const Brick b(400.0);
    return b;
}

void BM_Gradient(benchmark::State& state) {
    const Brick& b = brick();
    const GridGeometry& g = b.field.scalar.geometry();
    for (auto _ : state)
        benchmark::DoNotOptimize(computeGradients(b.field.scalar, g.vertexBox(), b.field.isovalue, 1e-3));
    state.SetItemsProcessed(state.iterations() * b.voxels());
}

// The single-pass baseline's kernel: central differences only.
void BM_CentralDifferences(benchmark::State& state) {
    const Brick& b = brick();
    const GridGeometry& g = b.field.scalar.geometry();
    BoxArray<Vec3f> out(g.vertexBox());
    const BoxView<float> view(b.field.scalar.data<float>(), g.vertexBox());
    for (auto _ : state) {
        centralDifferencesInto(view, g, g.vertexBox(), out);
        benchmark::DoNotOptimize(out.data());
    }
    state.SetItemsProcessed(state.iterations() * b.voxels());
}

void BM_Classify(benchmark::State& state) {
    const Brick& b = brick();
    const GridGeometry& g = b.field.scalar.geometry();
    BoxArray<std::uint8_t> flags(g.vertexBox());
    const BoxView<float> view(b.field.scalar.data<float>(), g.vertexBox());
    for (auto _ : state) {
        classifyInto(view, g, g.vertexBox(), b.field.isovalue, flags);
        benchmark::DoNotOptimize(flags.data());
    }
    state.SetItemsProcessed(state.iterations() * b.voxels());
}

void BM_Band(benchmark::State& state) {  // both passes (parallel over planes)
    const Brick& b = brick();
    const GridGeometry& g = b.field.scalar.geometry();
    for (auto _ : state) benchmark::DoNotOptimize(computeBand(b.gradients.flags, g, BandRadii(4, 2).levels()));
    state.SetItemsProcessed(state.iterations() * b.voxels());
}

// FINDRELIABLE restricted to its band (radius 11): voxels of the whole brick per second.
void findReliableInBand(benchmark::State& state, const Brick& b) {
    const GridGeometry& g = b.field.scalar.geometry();
    BoxArray<std::uint8_t> marks(g.vertexBox());
    for (auto _ : state) {
        findReliableInto(b.gradients, g, g.vertexBox(), ReliableParams{}, ReliabilityTest::FindReliable,
                         marks, &b.band, BandRadii(4, 2).findReliable);
        benchmark::DoNotOptimize(marks.data());
    }
    state.SetItemsProcessed(state.iterations() * b.voxels());
}
void BM_FindReliableInBand(benchmark::State& state) { findReliableInBand(state, brick()); }
void BM_FindReliableInBandNoisy(benchmark::State& state) { findReliableInBand(state, noisyBrick()); }

void BM_FindReliable(benchmark::State& state) {
    const Brick& b = brick();
    const GridGeometry& g = b.field.scalar.geometry();
    for (auto _ : state)
        benchmark::DoNotOptimize(findReliable(b.gradients, g, g.vertexBox(), ReliableParams{}));
    state.SetItemsProcessed(state.iterations() * b.voxels());
}

void BM_ExtendOnce(benchmark::State& state) {
    const Brick& b = brick();
    const GridGeometry& g = b.field.scalar.geometry();
    for (auto _ : state)
        benchmark::DoNotOptimize(
            extendReliableOnce(b.gradients, b.marks.findReliable, g, g.vertexBox(), ReliableParams{}));
    state.SetItemsProcessed(state.iterations() * b.voxels());
}

void BM_Feature(benchmark::State& state) {
    const Brick& b = brick();
    const GridGeometry& g = b.field.scalar.geometry();
    for (auto _ : state) {
        FeatureCounts c;
        benchmark::DoNotOptimize(computeIsoVertices(b.field.scalar, b.gradients, b.marks.reliable,
                                                    g.cubeBox(), b.field.isovalue, FeatureParams{}, c));
    }
    state.SetItemsProcessed(state.iterations() * Index(b.vertices.size()));  // active cubes/s
}

// The feature stage alone (selection and solve; the marks' bitsets made once). Argument 1:
// smooth vertices not kept (a run without vertices.ply), 0: every vertex placed.
void BM_FeatureFlange(benchmark::State& state) {
    const Brick& b = flange();
    FeatureParams params;
    params.smoothVertices = state.range(0) == 0;
    const GridGeometry& g = b.field.scalar.geometry();
    MarkBits bits(g);
    markBitsInto(b.gradients.flags, b.marks.reliable, g.vertexBox(), bits);
    BandSpans planeSpans(g, BandRadii(4, 2).levels());
    BoxArray<std::uint8_t> rowFlags = rowFlagArray(g);
    for (Index z = 0; z < g.dims.z; ++z)
        planeSpansInto(b.gradients.flags, g, z, planeSpans, rowFlags);
    const BoxView<float> view(b.field.scalar.data<float>(), g.vertexBox());
    std::vector<IsoVertex> vertices;  // kept, as the streaming engine keeps its tiles' lists
    for (auto _ : state) {
        FeatureCounts c;
        vertices.clear();
        appendIsoVertices(view, bits, g, g.cubeBox(), b.field.isovalue, params, c, vertices,
                          &rowFlags);
        benchmark::DoNotOptimize(vertices.data());
    }
    state.SetItemsProcessed(state.iterations() * Index(b.vertices.size()));  // active cubes/s
}

void BM_Sparsify(benchmark::State& state) {
    const Brick& b = brick();
    for (auto _ : state) benchmark::DoNotOptimize(sparsify(b.vertices));
    state.SetItemsProcessed(state.iterations() * Index(b.vertices.size()));
}

}  // namespace

BENCHMARK(BM_CentralDifferences)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_Gradient)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_Classify)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_Band)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_FindReliable)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_FindReliableInBand)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_FindReliableInBandNoisy)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_ExtendOnce)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_Feature)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_FeatureFlange)->Arg(0)->Arg(1)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_Sparsify)->Unit(benchmark::kMillisecond);
BENCHMARK_MAIN();
