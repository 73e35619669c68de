// Tests of stream.hpp: the streaming engine equals the in-memory path bit for bit, for every
// brick size (dividing the dims or not, thin last bricks) and thread count.
#include "sharpct/stream.hpp"

#include "sharpct/detail/engine_hooks.hpp"

#include "sharpct/io/memory_reader.hpp"
#include "sharpct/synth.hpp"

#include <oneapi/tbb/task_arena.h>

#include <gtest/gtest.h>

#include <cstring>
#include <string>
#include <type_traits>
#include <vector>

using namespace sharpct;

namespace {

Parameters parametersFor(const SynthField& f) {
    Parameters p;
    p.isovalue = f.isovalue;
    p.minGradient = 1e-3;
    return p;
}

bool sameVertex(const IsoVertex& a, const IsoVertex& b) {
    return a.cube == b.cube && a.type == b.type && a.selectedCount == b.selectedCount &&
           a.fallback == b.fallback &&
           std::memcmp(a.positionMm.data(), b.positionMm.data(), sizeof(Vec3d)) == 0 &&
           std::memcmp(a.direction.data(), b.direction.data(), sizeof(a.direction)) == 0;
}

struct Streamed {
    StreamResult result;
    std::vector<IsoVertex> vertices;
    std::vector<float> gradient;
    std::vector<std::uint8_t> reliable;
};

Streamed stream(const Volume& v, const Parameters& p, Index3 brick, int threads) {
    io::MemoryReader reader(v);
    Streamed s;
    const GridGeometry& g = v.geometry();
    s.gradient.assign(static_cast<std::size_t>(g.vertexCount()) * 3, -1.0f);
    s.reliable.assign(static_cast<std::size_t>(g.vertexCount()), 7);
    Index nextZ = 0;
    StreamSinks sinks;
    sinks.vertices = [&](const IsoVertex* c, std::size_t n) { s.vertices.insert(s.vertices.end(), c, c + n); };
    sinks.gradients = [&](const Box& b, const float* grad, const std::uint8_t* rel) {
        EXPECT_EQ(b.lo.z, nextZ);  // z order, no gaps
        EXPECT_EQ(b.size().x, g.dims.x);
        nextZ = b.hi.z;
        const std::size_t first = static_cast<std::size_t>(g.linearVertex(b.lo));
        std::memcpy(s.gradient.data() + 3 * first, grad, sizeof(float) * 3 * b.count());
        std::memcpy(s.reliable.data() + first, rel, b.count());
    };
    StreamOptions o;
    o.brick = brick;
    oneapi::tbb::task_arena arena(threads);
    arena.execute([&] { s.result = runStreaming(reader, p, o, sinks); });
    EXPECT_EQ(nextZ, g.dims.z);
    return s;
}

void expectEqual(const RunResult& ref, const Streamed& s, const std::string& what) {
    ASSERT_EQ(ref.vertices.size(), s.vertices.size()) << what;
    for (std::size_t i = 0; i < ref.vertices.size(); ++i)
        ASSERT_TRUE(sameVertex(ref.vertices[i], s.vertices[i])) << what << " vertex " << i;
    ASSERT_EQ(ref.features.size(), s.result.features.size()) << what;
    for (std::size_t i = 0; i < ref.features.size(); ++i)
        ASSERT_TRUE(sameVertex(ref.features[i], s.result.features[i])) << what << " feature " << i;
    EXPECT_EQ(std::memcmp(ref.gradients.gradient.data(), s.gradient.data(),
                          s.gradient.size() * sizeof(float)),
              0)
        << what;
    EXPECT_EQ(std::memcmp(ref.reliable.data(), s.reliable.data(), s.reliable.size()), 0) << what;
    EXPECT_EQ(ref.counts.activeCubes, s.result.counts.activeCubes) << what;
    EXPECT_EQ(ref.counts.edge, s.result.counts.edge) << what;
    EXPECT_EQ(ref.counts.corner, s.result.counts.corner) << what;
    EXPECT_EQ(ref.counts.fallbackFar, s.result.counts.fallbackFar) << what;
    EXPECT_EQ(ref.counts.fallbackNoGradient, s.result.counts.fallbackNoGradient) << what;
    EXPECT_EQ(ref.nearIsosurface.vertices, s.result.nearIsosurface.vertices) << what;
    EXPECT_EQ(ref.nearIsosurface.gradientsDefined, s.result.nearIsosurface.gradientsDefined) << what;
    EXPECT_EQ(ref.nearIsosurface.findReliable, s.result.nearIsosurface.findReliable) << what;
    EXPECT_EQ(ref.nearIsosurface.reliable, s.result.nearIsosurface.reliable) << what;
}

}  // namespace

TEST(Stream, EqualsInCoreForEveryBrickSizeAndThreadCount) {
    // Reduced Table 1 fields (the full sizes run in the CLI brick-invariance test).
    for (const char* name : {"cube", "twocube", "flange", "cone", "cannon", "annulus"}) {
        SynthSpec spec = defaultSynthSpec(name);
        spec.dims = {61, 53, 67};
        const SynthField f = synthesize(spec);
        const Parameters p = parametersFor(f);
        const RunResult ref = runInCore(f.scalar, p);
        ASSERT_GT(ref.vertices.size(), 100u) << name;
        for (Index b : {8, 16, 23, 37, 64, 67}) {
            for (int threads : {1, 2}) {
                const Streamed s = stream(f.scalar, p, {b, b, b}, threads);
                expectEqual(ref, s, std::string(name) + " brick " + std::to_string(b) +
                                        " threads " + std::to_string(threads));
            }
        }
        // The thin chunks the automatic choice makes (2 planes) and thinner.
        for (Index bz : {1, 2, 3})
            expectEqual(ref, stream(f.scalar, p, {16, 16, bz}, 2),
                        std::string(name) + " brick 16,16," + std::to_string(bz));
    }
}

TEST(Stream, NonCubicBricksAndOtherParameters) {
    SynthSpec spec = defaultSynthSpec("twocube");
    spec.dims = {50, 41, 77};
    spec.noise = 0.05;
    const SynthField f = synthesize(spec);
    Parameters p = parametersFor(f);
    p.reliable.extendIterations = 3;
    p.features.select.regionRadius = 3;
    p.sparsify.cornersFirst = false;
    const RunResult ref = runInCore(f.scalar, p);
    for (Index3 b : {Index3{13, 50, 9}, Index3{50, 7, 31}, Index3{9, 11, 100}})
        expectEqual(ref, stream(f.scalar, p, b, 2), "brick " + std::to_string(b.x) + "," +
                                                         std::to_string(b.y) + "," +
                                                         std::to_string(b.z));
}

TEST(Stream, UInt16Volume) {
    SynthSpec spec = defaultSynthSpec("flange");
    spec.dims = {48, 48, 40};
    spec.type = ScalarType::UInt16;
    spec.noise = 30;
    const SynthField f = synthesize(spec);
    Parameters p = parametersFor(f);
    p.minGradient = 1.0;
    expectEqual(runInCore(f.scalar, p), stream(f.scalar, p, {16, 16, 16}, 2), "uint16");
}

TEST(Stream, MemoryLimitTooSmallIsAClearError) {
    SynthSpec spec = defaultSynthSpec("cube");
    spec.dims = {200, 200, 30};
    const SynthField f = synthesize(spec);
    io::MemoryReader reader(f.scalar);
    StreamOptions o;
    o.memoryLimitBytes = 25 << 20;  // 1 MiB above the reserve
    try {
        runStreaming(reader, parametersFor(f), o, {});
        FAIL() << "expected ValueError";
    } catch (const ValueError& e) {
        EXPECT_NE(std::string(e.what()).find("--memory-limit 25 MiB is too small"), std::string::npos)
            << e.what();
    }
    // The footprint model drives the automatic chunk thickness: with room for the thinnest
    // chunks only, the engine takes the thickest chunk of that footprint, and no thicker.
    const Parameters p = parametersFor(f);
    auto footprint = [&](Index bz) {
        return streamingFootprint(f.scalar.geometry(), f.scalar.scalarType(), bz, p);
    };
    o.memoryLimitBytes = kReservedBytes + footprint(1);
    const StreamResult r = runStreaming(reader, p, o, {});
    EXPECT_EQ(r.estimatedBytes, footprint(1));
    EXPECT_LE(r.estimatedBytes + kReservedBytes, o.memoryLimitBytes);
    EXPECT_GT(footprint(r.brick.z + 1), o.memoryLimitBytes - kReservedBytes);
    // With a generous limit the largest ring stays at 16 planes (memory-frugal default).
    o.memoryLimitBytes = 1ull << 30;
    const StreamResult wide = runStreaming(reader, p, o, {});
    EXPECT_GT(wide.brick.z, r.brick.z);
    EXPECT_EQ(wide.ringPlanes, 16);
}

// The testing aid and the bench baseline are the engine's internals (detail::EngineHooks), not
// options a library user sees.
template <class T, class = void>
struct HasFailureHook : std::false_type {};
template <class T>
struct HasFailureHook<T, std::void_t<decltype(T::injectFailureAtChunk)>> : std::true_type {};
template <class T, class = void>
struct HasBaselineSwitch : std::false_type {};
template <class T>
struct HasBaselineSwitch<T, std::void_t<decltype(T::singlePass)>> : std::true_type {};
static_assert(!HasFailureHook<StreamOptions>::value && !HasBaselineSwitch<StreamOptions>::value);
static_assert(HasFailureHook<detail::EngineHooks>::value && HasBaselineSwitch<detail::EngineHooks>::value);

TEST(Stream, InjectedFailureNamesTheBrick) {
    SynthSpec spec = defaultSynthSpec("cube");
    spec.dims = {40, 40, 60};
    const SynthField f = synthesize(spec);
    io::MemoryReader reader(f.scalar);
    StreamOptions o;
    o.brick = {16, 16, 16};
    detail::EngineHooks hooks;
    hooks.injectFailureAtChunk = 2;
    // Chunks 0 and 1 hold cube planes below 2 * 16 (their planes less the feature stage's
    // offset); the cube's surface reaches beyond (checked by a run without the failure).
    Index highestPlane = -1;
    StreamSinks sinks;
    sinks.vertices = [&](const IsoVertex* v, std::size_t n) {
        for (std::size_t i = 0; i < n; ++i) highestPlane = std::max(highestPlane, v[i].cube.z);
    };
    detail::runStreaming(reader, parametersFor(f), o, sinks, {});
    EXPECT_GE(highestPlane, 32);
    highestPlane = -1;
    io::MemoryReader again(f.scalar);
    try {
        detail::runStreaming(again, parametersFor(f), o, sinks, hooks);
        FAIL() << "expected IoError";
    } catch (const IoError& e) {
        EXPECT_NE(std::string(e.what()).find("feature stage, brick x[0,16) y[0,16) z["),
                  std::string::npos)
            << e.what();
        EXPECT_NE(std::string(e.what()).find("injected failure"), std::string::npos);
    }
    EXPECT_LT(highestPlane, 32);  // nothing after the failing chunk
}

TEST(Stream, AnInterrupterStopsTheRunAfterTheChunkItAnswersTrue) {
    SynthSpec spec = defaultSynthSpec("cube");
    spec.dims = {40, 40, 60};
    const SynthField f = synthesize(spec);
    io::MemoryReader reader(f.scalar);
    struct StopAtFifth final : Interrupter {  // the first chunks' planes lie before the cube
        std::vector<double> asked;
        bool wasInterrupted(double done) override {
            asked.push_back(done);
            return asked.size() == 5;
        }
    } stop;
    StreamOptions o;
    o.brick = {16, 16, 8};
    o.interrupter = &stop;
    std::vector<IsoVertex> delivered;
    StreamSinks sinks;
    sinks.vertices = [&](const IsoVertex* v, std::size_t n) { delivered.insert(delivered.end(), v, v + n); };
    EXPECT_THROW(runStreaming(reader, parametersFor(f), o, sinks), Cancelled);
    ASSERT_EQ(stop.asked.size(), 5u);  // asked once per chunk, never again after true
    EXPECT_LT(stop.asked[4], 1.0);
    // What the five chunks delivered: the whole run's vertices below a cube plane that lies
    // within them (below 5 * 8), and nothing after.
    const std::vector<IsoVertex> stopped = std::move(delivered);
    delivered.clear();
    o.interrupter = nullptr;
    io::MemoryReader again(f.scalar);
    runStreaming(again, parametersFor(f), o, sinks);
    ASSERT_FALSE(stopped.empty());
    ASSERT_LT(stopped.size(), delivered.size());
    EXPECT_LT(stopped.back().cube.z, 40);
    EXPECT_NE(delivered[stopped.size()].cube.z, stopped.back().cube.z);  // whole planes
    for (std::size_t i = 0; i < stopped.size(); ++i) ASSERT_EQ(stopped[i].cube, delivered[i].cube) << i;
    // Never true: told the phases, every chunk asked with the share of planes the last stage
    // has finished (none after the first chunk, whose planes lie before the grid), the last at 1.
    struct Never final : Interrupter {
        std::vector<std::string> phases;
        std::vector<double> asked;
        void start(const char* phase) override { phases.emplace_back(phase); }
        bool wasInterrupted(double done) override {
            asked.push_back(done);
            return false;
        }
    } never;
    o.interrupter = &never;
    const StreamResult r = runStreaming(reader, parametersFor(f), o, {});
    EXPECT_EQ(never.phases, (std::vector<std::string>{"main pass", "sparsification"}));
    ASSERT_EQ(never.asked.size(), static_cast<std::size_t>(r.chunks));
    EXPECT_EQ(never.asked.front(), 0.0);
    for (std::size_t i = 1; i < never.asked.size(); ++i) EXPECT_LE(never.asked[i - 1], never.asked[i]);
    EXPECT_GT(never.asked[never.asked.size() - 2], 0.0);
    EXPECT_EQ(never.asked.back(), 1.0);
}

TEST(Stream, Table1FieldsAtFullSizeEqualInCore) {
    // The six Table 1 fields at their paper sizes; bricks {8, 16, 23, 37, 64, whole} x threads
    // {1, 2}. 23 and 37 divide none of the dims (thin last bricks everywhere).
    for (const char* name : {"cube", "annulus", "twocube", "flange", "cone", "cannon"}) {
        const SynthSpec spec = defaultSynthSpec(name);
        const SynthField f = synthesize(spec);
        const Parameters p = parametersFor(f);
        const RunResult ref = runInCore(f.scalar, p);
        for (Index b : {Index(8), Index(16), Index(23), Index(37), Index(64), spec.dims.x}) {
            for (int threads : {1, 2}) {
                expectEqual(ref, stream(f.scalar, p, {b, b, b}, threads),
                            std::string(name) + " brick " + std::to_string(b) + " threads " +
                                std::to_string(threads));
            }
        }
    }
}
