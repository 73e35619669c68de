// The streaming engine: stage kernels over z-chunks of bricks in a oneTBB flow graph.
// See stream.hpp for the model (chunk offsets, rings, memory bound).
#include "sharpct/stream.hpp"

#include <oneapi/tbb/flow_graph.h>
#include <oneapi/tbb/parallel_for.h>

#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <memory>
#include <tuple>

namespace sharpct {

namespace {

using Clock = std::chrono::steady_clock;
namespace flow = oneapi::tbb::flow;

constexpr Index kMaxAutoRingPlanes = 64;

Index nextPow2(Index v) {
    Index p = 1;
    while (p < v) p <<= 1;
    return p;
}

/// Chunk offsets O_s of the stages (see stream.hpp): stage s's chunk k starts O_s planes
/// before k*bz, the sum of the halos of the stages up to s.
struct StageLayout {
    std::vector<std::string> names;  // read, gradient, findreliable, extend1.., feature
    std::vector<Index> offsets;
    Index regionRadius = 4;

    explicit StageLayout(const Parameters& p) {
        regionRadius = p.features.select.regionRadius;
        names = {"read", "gradient", "reliability"};
        offsets = {0, 1, 4};  // gradient reads scalars +-1; FINDRELIABLE gradients +-3
        for (int i = 0; i < p.reliable.extendIterations; ++i) {
            names.push_back("extend" + std::to_string(i + 1));
            offsets.push_back(offsets.back() + 3);  // marks and gradients +-3
        }
        names.push_back("feature");
        // A cube's region reaches vertices c - r .. c + r + 1.
        offsets.push_back(offsets.back() + regionRadius + 1);
    }
    Index featureOffset() const { return offsets.back(); }
    /// Ring planes for chunk thickness bz: everything from the feature stage's lowest read to
    /// the reader's newest plane, with kChunksInFlight chunks admitted.
    Index ringPlanes(Index bz) const {
        return nextPow2(kChunksInFlight * bz + featureOffset() + regionRadius);
    }
};

/// Planes [k*bz - offset, (k+1)*bz - offset) clipped to [0, limit), full x,y extent `xy`.
Box chunkBox(Index k, Index bz, Index offset, Index limit, const Index3& xy) {
    const Index z0 = std::clamp<Index>(k * bz - offset, 0, limit);
    const Index z1 = std::clamp<Index>((k + 1) * bz - offset, 0, limit);
    return {{0, 0, z0}, {xy.x, xy.y, z1}};
}

std::vector<Box> tiles(const Box& chunk, Index bx, Index by) {
    std::vector<Box> out;
    if (chunk.empty()) return out;
    for (Index y = chunk.lo.y; y < chunk.hi.y; y += by)
        for (Index x = chunk.lo.x; x < chunk.hi.x; x += bx)
            out.push_back({{x, y, chunk.lo.z},
                           {std::min(x + bx, chunk.hi.x), std::min(y + by, chunk.hi.y), chunk.hi.z}});
    return out;
}

std::string describe(const Box& b) {
    char buf[160];
    std::snprintf(buf, sizeof buf, "brick x[%ld,%ld) y[%ld,%ld) z[%ld,%ld)", long(b.lo.x),
                  long(b.hi.x), long(b.lo.y), long(b.hi.y), long(b.lo.z), long(b.hi.z));
    return buf;
}

/// Run f, re-throwing any sharpct error with the stage and brick in front of its message (one
/// clear message naming where it failed; the file name is already in the original).
template <class F>
void located(const std::string& stage, const Box& box, F&& f) {
    const std::string where = stage + " stage, " + describe(box) + ": ";
    try {
        f();
    } catch (const IoError& e) {
        throw IoError(where + e.what());
    } catch (const FormatError& e) {
        throw FormatError(where + e.what());
    } catch (const ValueError& e) {
        throw ValueError(where + e.what());
    }
}

/// Parallel over the tiles of a chunk (each task owns its brick of the output).
template <class F>
void forTiles(const std::vector<Box>& t, const std::string& stage, F&& f) {
    oneapi::tbb::parallel_for(std::size_t(0), t.size(), [&](std::size_t i) {
        located(stage, t[i], [&] { f(t[i]); });
    });
}

/// Count marked values over a box of a (ring) array.
template <class T, class Pred>
Index countIn(const BoxArray<T>& a, const Box& box, Pred&& pred) {
    Index n = 0;
    for (Index z = box.lo.z; z < box.hi.z; ++z)
        for (Index y = box.lo.y; y < box.hi.y; ++y) {
            const T* row = a.data() + a.offset({box.lo.x, y, z});
            for (Index x = 0; x < box.hi.x - box.lo.x; ++x) n += pred(row[x]) ? 1 : 0;
        }
    return n;
}

/// Copy a box of a (ring) array into a contiguous buffer.
template <class T>
void gather(const BoxArray<T>& a, const Box& box, T* out) {
    const std::size_t row = static_cast<std::size_t>(box.hi.x - box.lo.x);
    for (Index z = box.lo.z; z < box.hi.z; ++z)
        for (Index y = box.lo.y; y < box.hi.y; ++y) {
            std::copy_n(a.data() + a.offset({box.lo.x, y, z}), row, out);
            out += row;
        }
}

class Progress {
public:
    Progress(bool enabled, Index chunks, Index voxels)
        : mEnabled(enabled && ::isatty(STDERR_FILENO)), mChunks(chunks), mVoxels(voxels),
          mStart(Clock::now()) {}
    void update(Index done) {
        if (!mEnabled) return;
        const double s = std::chrono::duration<double>(Clock::now() - mStart).count();
        const double fraction = double(done) / double(mChunks);
        const double mvps = s > 0 ? fraction * double(mVoxels) / s / 1e6 : 0.0;
        const double eta = fraction > 0 ? s * (1.0 - fraction) / fraction : 0.0;
        std::fprintf(stderr, "\rsharpct: chunk %ld/%ld  %.1f Mvoxel/s  ETA %.0f s   ", long(done),
                     long(mChunks), mvps, eta);
        if (done == mChunks) std::fprintf(stderr, "\n");
        std::fflush(stderr);
    }

private:
    bool mEnabled;
    Index mChunks, mVoxels;
    Clock::time_point mStart;
};

template <class T>
class Engine {
public:
    Engine(io::VolumeReader& reader, const Parameters& params, const StreamOptions& options,
           const StreamSinks& sinks, const StageLayout& layout, Index3 brick, StreamResult& result)
        : mReader(reader), mParams(params), mOptions(options), mSinks(sinks), mLayout(layout),
          mGeom(reader.info().geometry), mBrick(brick), mResult(result) {}

    void run() {
        const Index3 n = mGeom.dims;
        const Index bz = mBrick.z;
        const Index ring = mLayout.ringPlanes(bz);
        const Box all = mGeom.vertexBox();
        mScalars = BoxArray<T>(all, ring, T{});
        mGradients = makeGradientField(all, ring);
        mMarks.clear();
        // One ring of marks for FINDRELIABLE and one per EXTEND iteration.
        for (int i = 0; i <= mParams.reliable.extendIterations; ++i)
            mMarks.emplace_back(all, ring, std::uint8_t{0});
        const Index chunks = (n.z - 1 + mLayout.featureOffset() + bz - 1) / bz;
        mResult.chunks = chunks;
        mResult.ringPlanes = ring;
        mSeconds.assign(mLayout.names.size() + 1, 0.0);

        Progress progress(mOptions.progress, chunks, mGeom.vertexCount());
        flow::graph g;
        Index next = 0;
        flow::input_node<Index> source(g, [&](oneapi::tbb::flow_control& fc) -> Index {
            if (next >= chunks) {
                fc.stop();
                return 0;
            }
            return next++;
        });
        flow::limiter_node<Index> limiter(g, static_cast<std::size_t>(kChunksInFlight));
        // One serial node per stage: chunks pass through each in order; a stage parallelises
        // over the bricks (tiles) of its chunk. Stages run concurrently on different chunks.
        std::vector<std::unique_ptr<flow::function_node<Index, Index>>> stages;
        for (std::size_t s = 0; s + 1 < mLayout.names.size(); ++s) {
            stages.push_back(std::make_unique<flow::function_node<Index, Index>>(
                g, flow::serial, [this, s](Index k) {
                    timed(s, [&] { stage(s, k); });
                    return k;
                }));
        }
        struct Chunk {
            Index k = 0;
            std::shared_ptr<std::vector<IsoVertex>> vertices;
        };
        const std::size_t featureStage = mLayout.names.size() - 1;
        flow::function_node<Index, Chunk> feature(g, flow::serial, [&](Index k) {
            Chunk c{k, nullptr};
            timed(featureStage, [&] { c.vertices = features(k); });
            return c;
        });
        Index collected = 0;
        flow::function_node<Chunk, flow::continue_msg> collect(g, flow::serial, [&](const Chunk& c) {
            timed(featureStage + 1, [&] { this->collect(*c.vertices); });
            progress.update(++collected);
            return flow::continue_msg();
        });
        // A serial node runs one message at a time but may pass its results on out of order;
        // a sequencer in front of every node restores chunk order, which the chained offsets
        // (chunk k after chunk k-1 of the same stage) and the ordered outputs rely on.
        std::vector<std::unique_ptr<flow::sequencer_node<Index>>> inOrder;
        for (std::size_t s = 0; s <= stages.size(); ++s)
            inOrder.push_back(
                std::make_unique<flow::sequencer_node<Index>>(g, [](Index k) { return std::size_t(k); }));
        flow::sequencer_node<Chunk> chunksInOrder(g, [](const Chunk& c) { return std::size_t(c.k); });

        flow::make_edge(source, limiter);
        flow::make_edge(limiter, *inOrder[0]);
        for (std::size_t s = 0; s < stages.size(); ++s) {
            flow::make_edge(*inOrder[s], *stages[s]);
            flow::make_edge(*stages[s], *inOrder[s + 1]);
        }
        flow::make_edge(*inOrder.back(), feature);
        flow::make_edge(feature, chunksInOrder);
        flow::make_edge(chunksInOrder, collect);
        flow::make_edge(collect, limiter.decrementer());
        source.activate();
        // An exception in any node cancels the graph and is rethrown here.
        g.wait_for_all();

        for (std::size_t s = 0; s < mLayout.names.size(); ++s)
            mResult.stageSeconds[mLayout.names[s]] = mSeconds[s];
        mResult.stageSeconds["collect"] = mSeconds.back();
        mResult.features = sparsify(mCandidates, mParams.sparsify);
        mResult.bricks = chunks * Index(tiles({{0, 0, 0}, {n.x, n.y, 1}}, mBrick.x, mBrick.y).size());
    }

private:
    template <class F>
    void timed(std::size_t s, F&& f) {
        const auto t0 = Clock::now();
        f();
        mSeconds[s] += std::chrono::duration<double>(Clock::now() - t0).count();
    }

    void stage(std::size_t s, Index k) {
        const Index3 n = mGeom.dims;
        const Box chunk = chunkBox(k, mBrick.z, mLayout.offsets[s], n.z, n);
        if (chunk.empty()) return;
        const std::string& name = mLayout.names[s];
        if (s == 0) {
            located(name, chunk, [&] { read(chunk); });
            return;
        }
        const std::vector<Box> t = tiles(chunk, mBrick.x, mBrick.y);
        if (s == 1) {
            const BoxView<T> scalars = mScalars.view();
            forTiles(t, name, [&](const Box& b) {
                computeGradientsInto(scalars, mGeom, b, mParams.isovalue, mParams.minGradient,
                                     mGradients);
            });
            mResult.gradientsDefined +=
                countIn(mGradients.flags, chunk, [](std::uint8_t f) { return f & kGradientDefined; });
        } else if (s == 2) {
            forTiles(t, name, [&](const Box& b) {
                findReliableInto(mGradients, mGeom, b, mParams.reliable,
                                 ReliabilityTest::FindReliable, mMarks[0]);
            });
            mResult.findReliableCount += countIn(mMarks[0], chunk, [](std::uint8_t m) { return m != 0; });
        } else {
            const std::size_t i = s - 2;  // extend iteration i reads marks i-1, writes marks i
            forTiles(t, name, [&](const Box& b) {
                extendReliableOnceInto(mGradients, mMarks[i - 1], mGeom, b, mParams.reliable,
                                       mMarks[i]);
            });
        }
        if (s == mLayout.names.size() - 2) finalMarks(chunk);
    }

    /// Read a chunk straight into the scalar ring: at most two runs of contiguous planes.
    void read(const Box& chunk) {
        const Index planes = mScalars.ringPlanes();
        for (Index z = chunk.lo.z; z < chunk.hi.z;) {
            const Index slot = z & (planes - 1);
            const Index z1 = std::min(chunk.hi.z, z + (planes - slot));
            const Box run{{0, 0, z}, {chunk.hi.x, chunk.hi.y, z1}};
            mReader.readBox(run, mScalars.data() + mScalars.offset(run.lo));
            z = z1;
        }
    }

    /// The last EXTEND iteration's chunk is final: count it and hand it to the gradients sink.
    void finalMarks(const Box& chunk) {
        const BoxArray<std::uint8_t>& marks = mMarks.back();
        mResult.reliableCount += countIn(marks, chunk, [](std::uint8_t m) { return m != 0; });
        if (!mSinks.gradients) return;
        const std::size_t count = static_cast<std::size_t>(chunk.count());
        std::vector<Vec3f> g(count);
        std::vector<std::uint8_t> r(count);
        gather(mGradients.gradient, chunk, g.data());
        gather(marks, chunk, r.data());
        mSinks.gradients(chunk, g.data()->data(), r.data());
    }

    std::shared_ptr<std::vector<IsoVertex>> features(Index k) {
        auto out = std::make_shared<std::vector<IsoVertex>>();
        const Box cubes = mGeom.cubeBox();
        const Box chunk = chunkBox(k, mBrick.z, mLayout.featureOffset(), cubes.hi.z, cubes.hi);
        const std::vector<Box> t = tiles(chunk, mBrick.x, mBrick.y);
        std::vector<std::vector<IsoVertex>> parts(t.size());
        std::vector<FeatureCounts> counts(t.size());
        const BoxView<T> scalars = mScalars.view();
        oneapi::tbb::parallel_for(std::size_t(0), t.size(), [&](std::size_t i) {
            located("feature", t[i], [&] {
                if (k == mOptions.injectFailureAtChunk && i == 0)
                    throw IoError("injected failure (testing aid --inject-failure)");
                parts[i] = computeIsoVertices(scalars, mGradients, mMarks.back(), mGeom, t[i],
                                              mParams.isovalue, mParams.features, counts[i]);
            });
        });
        for (std::size_t i = 0; i < t.size(); ++i) {
            out->insert(out->end(), parts[i].begin(), parts[i].end());
            mResult.counts += counts[i];
        }
        // Global output order is cube order (z, y, x), whatever the tiling.
        std::sort(out->begin(), out->end(), [](const IsoVertex& a, const IsoVertex& b) {
            return std::tie(a.cube.z, a.cube.y, a.cube.x) < std::tie(b.cube.z, b.cube.y, b.cube.x);
        });
        return out;
    }

    /// The per-chunk sparsify node: stream the vertices out and keep the sharp candidates for
    /// the global pass. (A chunk cannot delete candidates on its own: whether one survives
    /// depends on better candidates in neighbouring chunks.)
    void collect(const std::vector<IsoVertex>& vertices) {
        if (mSinks.vertices) mSinks.vertices(vertices);
        for (const IsoVertex& v : vertices)
            if (v.type != VertexType::Smooth) mCandidates.push_back(v);
    }

    io::VolumeReader& mReader;
    const Parameters& mParams;
    const StreamOptions& mOptions;
    const StreamSinks& mSinks;
    const StageLayout& mLayout;
    GridGeometry mGeom;
    Index3 mBrick;
    StreamResult& mResult;

    BoxArray<T> mScalars;
    GradientField mGradients;
    std::vector<BoxArray<std::uint8_t>> mMarks;  // FINDRELIABLE, then each EXTEND iteration
    std::vector<IsoVertex> mCandidates;
    std::vector<double> mSeconds;
};

}  // namespace

std::uint64_t streamingFootprint(const GridGeometry& geom, ScalarType type, Index chunkPlanes,
                                 const Parameters& params, bool writesGradients) {
    const StageLayout layout(params);
    const std::uint64_t plane = static_cast<std::uint64_t>(geom.dims.x * geom.dims.y);
    const std::uint64_t ring = static_cast<std::uint64_t>(layout.ringPlanes(chunkPlanes));
    const std::uint64_t perVoxel = scalarSize(type) + 2 * sizeof(Vec3f) + 1 +
                                   static_cast<std::uint64_t>(params.reliable.extendIterations + 1);
    // Rings, plus one chunk of gradients and marks gathered for the gradients sink, plus the
    // HDF5 chunk cache of gradients.h5 (one row of 32-plane chunks per dataset, at most
    // 64 MiB each: see io/gradients_h5.cpp).
    std::uint64_t bytes = ring * plane * perVoxel;
    if (writesGradients) {
        const std::uint64_t row = 32 * plane;
        bytes += static_cast<std::uint64_t>(chunkPlanes) * plane * (sizeof(Vec3f) + 1) +
                 std::min<std::uint64_t>(row * sizeof(Vec3f), 64ull << 20) +
                 std::min<std::uint64_t>(row, 64ull << 20);
    }
    return bytes;
}

std::uint64_t defaultMemoryLimit() {
    const long pages = ::sysconf(_SC_PHYS_PAGES), pageSize = ::sysconf(_SC_PAGE_SIZE);
    if (pages <= 0 || pageSize <= 0) return 4ull << 30;
    return static_cast<std::uint64_t>(pages) * static_cast<std::uint64_t>(pageSize) / 2;
}

Index3 chooseBrick(const io::VolumeInfo& info, const Parameters& params,
                   const StreamOptions& options) {
    const GridGeometry& geom = info.geometry;
    const StageLayout layout(params);
    Index3 brick = options.brick;
    brick.x = brick.x > 0 ? brick.x : 64;
    brick.y = brick.y > 0 ? brick.y : 64;
    const std::uint64_t total = options.memoryLimitBytes ? options.memoryLimitBytes : defaultMemoryLimit();
    // The limit caps the whole process: keep room for code, libraries, I/O buffers and caches.
    const std::uint64_t limit = total > kReservedBytes ? total - kReservedBytes : 0;
    if (brick.z <= 0) {
        // The thickest chunk whose ring has at most kMaxAutoRingPlanes planes and whose
        // footprint fits the limit. Thicker chunks buy little (per-chunk overhead is a few
        // task spawns) and cost memory, so the default stays modest even with a large limit.
        for (Index bz = 128; bz >= 4 && brick.z <= 0; --bz)
            if (layout.ringPlanes(bz) <= kMaxAutoRingPlanes &&
                streamingFootprint(geom, info.type, bz, params, options.writesGradients) <= limit)
                brick.z = bz;
        if (brick.z <= 0) brick.z = 4;  // too small: reported below
    }
    const std::uint64_t need =
        streamingFootprint(geom, info.type, brick.z, params, options.writesGradients);
    if (need > limit) {
        const auto mib = [](std::uint64_t b) { return std::to_string((b + (1u << 20) - 1) >> 20); };
        throw ValueError(info.sourcePath + ": --memory-limit " + mib(total) + " MiB is too small for " +
                         std::to_string(geom.dims.x) + "x" + std::to_string(geom.dims.y) +
                         " slices with " + std::to_string(brick.z) + "-plane chunks: streaming needs " +
                         mib(need + kReservedBytes) + " MiB (memory grows with the slice size)");
    }
    return brick;
}

StreamResult runStreaming(io::VolumeReader& reader, const Parameters& params,
                          const StreamOptions& options, const StreamSinks& sinks) {
    const io::VolumeInfo& info = reader.info();
    const GridGeometry& geom = info.geometry;
    if (geom.dims.x < 2 || geom.dims.y < 2 || geom.dims.z < 2)
        throw FormatError(info.sourcePath + ": needs at least 2 samples per axis");
    const StageLayout layout(params);
    StreamResult result;
    const Index3 brick = chooseBrick(info, params, options);
    result.brick = brick;
    result.estimatedBytes =
        streamingFootprint(geom, info.type, brick.z, params, options.writesGradients);
    visitScalarType(info.type, [&](auto tag) {
        Engine<decltype(tag)>(reader, params, options, sinks, layout, brick, result).run();
        return 0;
    });
    return result;
}

}  // namespace sharpct
