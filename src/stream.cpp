// The streaming engine: stage kernels over z-chunks of bricks in a oneTBB flow graph.
// See stream.hpp for the model (chunk offsets, rings, memory bound).
#include "sharpct/stream.hpp"

#include "sharpct/band.hpp"
#include "sharpct/detail/engine_hooks.hpp"
#include "sharpct/detail/row_scan.hpp"
#include "sharpct/error.hpp"
#include "sharpct/io/gradients_h5.hpp"
#include "sharpct/io/plane_window.hpp"
#include "sharpct/sparsify.hpp"
#include "io/record_file.hpp"
#include "sharpct/smooth.hpp"
#include "sharpct/stats.hpp"

#include <oneapi/tbb/flow_graph.h>
#include <oneapi/tbb/parallel_for.h>

#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <memory>
#include <mutex>
#include <tuple>
#include <type_traits>

namespace sharpct {

namespace {

using Clock = std::chrono::steady_clock;
namespace flow = oneapi::tbb::flow;

constexpr Index kMaxAutoRingPlanes = 16;
constexpr Index kDefaultTileRows = 16;

enum class StageKind { Read, Smooth, Classify, Gradient, Reliability, Extend, Feature, CentralDifference };

struct Stage {
    std::string name;
    StageKind kind;
    Index offset;  ///< O_s: chunk k covers planes [k*bz - O_s, (k+1)*bz - O_s)
};

/// The stages and their chunk offsets (see stream.hpp), and the ring of every array: an array
/// produced by stage p (offset O_p) and read by stage c down to h planes below c's chunk
/// must hold, with kChunksInFlight = 2 chunks admitted, 2*bz + O_c + h - O_p planes (rings of
/// any plane count: brick.hpp).
struct StageLayout {
    std::vector<Stage> stages;
    Index regionRadius = 4;
    BandRadii radii;
    bool singlePass = false;
    bool bandLimited = true;  // normals in a band ring
    SmoothKernel smoothing;   // active: a smooth stage between read and classify
    Index smoothOffset = 0;   // its z radius
    Index gradientOffset = 0, featureOffset = 0, lastMarksOffset = 0;

    /// Arrays kept in rings. Scalars: what the stages after read (or smooth) read; with
    /// smoothing, Raw holds the samples read and SmoothXY the planes smoothed in x and y.
    enum Array { Scalars, Flags, PlaneSpans, Band, Normals, Raw, SmoothXY, Marks0 };

    StageLayout(const Parameters& p, bool singlePassBaseline)
        : regionRadius(p.features.select.regionRadius),
          radii(p.features.select.regionRadius, p.reliable.extendIterations),
          singlePass(singlePassBaseline),
          bandLimited(p.bandLimited) {
        if (singlePass) {
            stages = {{"read", StageKind::Read, 0}, {"gradient", StageKind::CentralDifference, 1}};
            return;
        }
        // smooth's z pass reads xy-smoothed planes +R; classify reads scalars +1; the band's
        // z pass reads in-plane spans +cap; FINDRELIABLE reads normals +3; each EXTEND marks
        // +3; a cube's region reaches c + r + 1.
        smoothing = SmoothKernel(p.smoothSigmaVoxels);
        smoothOffset = smoothing.active() ? smoothing.radius(2) : 0;
        const Index cap = radii.cap();
        const Index s = smoothOffset;
        gradientOffset = s + 1 + cap;
        stages = {{"read", StageKind::Read, 0}};
        if (smoothing.active()) stages.push_back({"smooth", StageKind::Smooth, s});
        stages.push_back({"classify", StageKind::Classify, s + 1});
        stages.push_back({"gradient", StageKind::Gradient, gradientOffset});
        stages.push_back({"reliability", StageKind::Reliability, gradientOffset + 3});
        for (int i = 0; i < p.reliable.extendIterations; ++i)
            stages.push_back({"extend" + std::to_string(i + 1), StageKind::Extend,
                              stages.back().offset + 3});
        lastMarksOffset = stages.back().offset;
        featureOffset = lastMarksOffset + regionRadius + 1;
        stages.push_back({"feature", StageKind::Feature, featureOffset});
    }
    int extendIterations() const { return static_cast<int>(radii.extendIterations); }
    /// Index of the first EXTEND stage.
    std::size_t firstExtend() const { return smoothing.active() ? 5 : 4; }
    Index marksArrays() const { return singlePass ? 0 : extendIterations() + 1; }

    /// Ring planes of array a (Marks0 + i: marks after i EXTEND iterations) for chunks of bz.
    Index ringPlanes(int a, Index bz) const {
        const Index twoChunks = kChunksInFlight * bz;
        if (singlePass) return twoChunks + 2;  // scalars (gradient reads +-1), gradients
        const Index r = regionRadius;
        const Index G = gradientOffset, F = featureOffset, E = lastMarksOffset, S = smoothOffset;
        switch (a) {
            case Scalars: return twoChunks + F + r + 1 - S;  // physical gradients at c-r
            // Smooth reads each chunk's raw planes as they arrive (the reader fills the next
            // chunk meanwhile), and its z pass reads the xy planes 2R below the new ones.
            case Raw: return smoothing.active() ? twoChunks : 0;
            case SmoothXY: return smoothing.active() ? bz + 2 * S : 0;
            case Flags: return twoChunks + F + r - 1;
            // In-plane spans: the band's z pass; their row flags: also the feature stage.
            case PlaneSpans: return twoChunks + std::max(G + radii.cap(), F) - 1;
            case Band: return twoChunks + E - G;
            case Normals: return twoChunks + E + 3 - G;  // read by the EXTEND stages last
            default: {
                const Index i = a - Marks0;  // produced at G + 3 + 3i
                const Index produced = G + 3 + 3 * i;
                return i == extendIterations() ? twoChunks + F + r - produced : twoChunks + 6;
            }
        }
    }
    /// Bytes of every ring, for chunks of bz planes of nx x ny vertices.
    std::uint64_t ringBytes(Index bz, ScalarType type, Index nx, Index ny) const {
        const auto planes = [&](int a) { return static_cast<std::uint64_t>(ringPlanes(a, bz)); };
        const auto plane = static_cast<std::uint64_t>(nx * ny);
        if (singlePass) return planes(Scalars) * (scalarSize(type) + sizeof(Vec3f)) * plane;
        const std::uint64_t work = smoothing.active() ? sizeof(float) : scalarSize(type);
        std::uint64_t bytes =
            (planes(Scalars) * work + planes(Flags)) * plane +
            (planes(Raw) * scalarSize(type) + planes(SmoothXY) * sizeof(float)) * plane +
            (bandLimited ? NormalArray::bandRingBytes(nx, ny, ringPlanes(Normals, bz))
                         : planes(Normals) * sizeof(Vec3f) * plane);
        for (Index i = 0; i < marksArrays(); ++i) bytes += planes(Marks0 + static_cast<int>(i)) * plane;
        // Row spans and row flags: a few words a row.
        const std::size_t levels = radii.levels().size();
        bytes += planes(PlaneSpans) * (BandSpans::planeBytes(ny, levels) + static_cast<std::uint64_t>(ny)) +
                 planes(Band) * BandSpans::planeBytes(ny, levels);
        return bytes;
    }
    /// The ring the automatic chunk thickness keeps within kMaxAutoRingPlanes: the largest.
    Index largestRingPlanes(Index bz) const {
        return ringPlanes(singlePass ? Scalars : Normals, bz);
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
void located(const std::string& stage, const Box& box, const Index3& base, F&& f) {
    // In the reported grid's indices (a window's box plus its indexBase).
    const std::string where = stage + " stage, " + describe({box.lo + base, box.hi + base}) + ": ";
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
void forTiles(const std::vector<Box>& t, const std::string& stage, const Index3& base, F&& f) {
    oneapi::tbb::parallel_for(std::size_t(0), t.size(), [&](std::size_t i) {
        located(stage, t[i], base, [&] { f(t[i]); });
    });
}

static_assert(kNearIsosurface == 2 && kGradientDefined == 1, "the bits detail::countNear reads");

/// Marked vertices of a box that are endpoints of bipolar edges.
Index countReliableNear(const BoxArray<std::uint8_t>& flags, const BoxArray<std::uint8_t>& marks,
                        const Box& box, const BoxArray<std::uint8_t>* rowFlags) {
    Index n = 0;
    for (Index z = box.lo.z; z < box.hi.z; ++z)
        for (Index y = box.lo.y; y < box.hi.y; ++y) {
            if (rowFlags && !((*rowFlags)({0, y, z}) & kRowHasNear)) continue;
            n += detail::countNear(flags.data() + flags.offset({box.lo.x, y, z}),
                                   marks.data() + marks.offset({box.lo.x, y, z}), box.hi.x - box.lo.x)
                     .marked;
        }
    return n;
}

/// Smallest and largest sample of a box (stats.hpp's kernel): a plane's rows at once where
/// they are whole rows of the view (then contiguous), else a row at a time.
template <class T>
std::pair<double, double> boxRange(const BoxView<T>& s, const Box& box) {
    SampleRange r;
    const bool wholeRows = box.lo.x == s.box().lo.x && box.hi.x == s.box().hi.x;
    const auto width = static_cast<std::size_t>(box.hi.x - box.lo.x);
    const Index rowsAtOnce = wholeRows ? box.hi.y - box.lo.y : 1;
    for (Index z = box.lo.z; z < box.hi.z; ++z)
        for (Index y = box.lo.y; y < box.hi.y; y += rowsAtOnce) {
            const SampleRange part = sampleMinMax(s.data() + s.offset({box.lo.x, y, z}),
                                                  width * static_cast<std::size_t>(rowsAtOnce));
            r.lo = std::min(r.lo, part.lo);
            r.hi = std::max(r.hi, part.hi);
        }
    return {r.lo, r.hi};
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

/// The engine over samples of type T, its stages reading scalars of type W: T itself, or
/// float when the samples are smoothed first (a smooth stage fills a float ring).
template <class T, class W>
class Engine {
public:
    Engine(io::VolumeReader& reader, const Parameters& params, const StreamOptions& options,
           const StreamSinks& sinks, const StageLayout& layout, Index3 brick, Index injectFailureAtChunk,
           StreamResult& result)
        : mReader(reader), mParams(params), mOptions(options), mSinks(sinks), mLayout(layout),
          mGeom(reader.info().geometry), mBrick(brick), mInjectFailureAtChunk(injectFailureAtChunk),
          mResult(result) {}

    void run() {
        allocateRings();
        const Index bz = mBrick.z;
        const Index lastOffset = mLayout.singlePass ? 1 : mLayout.featureOffset;
        const Index chunks = (mGeom.dims.z - 1 + lastOffset + bz - 1) / bz;
        mResult.chunks = chunks;
        mResult.ringPlanes = mLayout.largestRingPlanes(bz);
        mNearByPlane.assign(static_cast<std::size_t>(mGeom.dims.z), {});
        mChunkCounts.assign(static_cast<std::size_t>(chunks), {});
        mSeconds.assign(mLayout.stages.size() + 1, 0.0);
        mTileVertices.assign(static_cast<std::size_t>(kChunksInFlight), {});
        mFeatureTiles.assign(static_cast<std::size_t>(kChunksInFlight), {});
        mFeatureChunks.assign(static_cast<std::size_t>(kChunksInFlight), {});
        runGraph(chunks, lastOffset);
        finishResults(chunks);
    }

private:
    /// Every stage's ring (StageLayout): the scalars, and for the method its flags, normals,
    /// band spans and marks; for the baseline its gradients.
    void allocateRings() {
        const Index bz = mBrick.z;
        const Box all = mGeom.vertexBox();
        auto ring = [&](int a) { return mLayout.ringPlanes(a, bz); };
        mScalars = BoxArray<W>(all, ring(StageLayout::Scalars), W{});
        if (mLayout.smoothing.active()) {
            mRaw = BoxArray<T>(all, ring(StageLayout::Raw), T{});
            mSmoothXY = BoxArray<float>(all, ring(StageLayout::SmoothXY), 0.0f);
        }
        if (mLayout.singlePass) {
            mBaselineGradients = BoxArray<Vec3f>(all, ring(StageLayout::Scalars), Vec3f{});
        } else {
            mGradients.flags = BoxArray<std::uint8_t>(all, ring(StageLayout::Flags), 0);
            // With a band, each plane keeps its rows' band spans only (a fifth of the planes
            // on (a)): fewer first touches, the same values where anything reads them.
            mGradients.normal = mParams.bandLimited
                                    ? NormalArray::bandRing(all, ring(StageLayout::Normals))
                                    : NormalArray(all, ring(StageLayout::Normals));
            mPlaneSpans = BandSpans(mGeom, mLayout.radii.levels(), ring(StageLayout::PlaneSpans));
            mRowNear = rowFlagArray(mGeom, ring(StageLayout::PlaneSpans));
            mBand = BandSpans(mGeom, mLayout.radii.levels(), ring(StageLayout::Band));
            mMarkBits = MarkBits(
                mGeom, ring(StageLayout::Marks0 + static_cast<int>(mLayout.marksArrays() - 1)));
            // One ring of marks for FINDRELIABLE and one per EXTEND iteration.
            mMarks.clear();
            for (Index i = 0; i < mLayout.marksArrays(); ++i)
                mMarks.emplace_back(all, ring(StageLayout::Marks0 + static_cast<int>(i)),
                                    std::uint8_t{0});
        }
    }

    /// The flow graph (see the file comment): the chunks through every stage and the collect
    /// node, at most kChunksInFlight at a time, the interrupter asked after each.
    void runGraph(Index chunks, Index lastOffset) {
        const Index3 n = mGeom.dims;
        const Index bz = mBrick.z;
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
        // One serial node per stage, then the collect node: chunks pass through each in order;
        // a stage parallelises over the bricks (tiles) of its chunk. Stages run concurrently
        // on different chunks.
        std::vector<std::unique_ptr<flow::function_node<Index, Index>>> nodes;
        for (std::size_t s = 0; s < mLayout.stages.size(); ++s) {
            nodes.push_back(std::make_unique<flow::function_node<Index, Index>>(
                g, flow::serial, [this, s](Index k) {
                    timed(s, [&] { stage(s, k); });
                    return k;
                }));
        }
        Index collected = 0;
        flow::function_node<Index, flow::continue_msg> collect(g, flow::serial, [&](Index k) {
            timed(mLayout.stages.size(), [&] { this->collect(k); });
            ++collected;
            // The share done: planes the last stage has finished (its first chunks cover the
            // planes before the grid, and count nothing). Throwing cancels the graph;
            // wait_for_all rethrows it.
            const double done = std::clamp(double(collected * bz - lastOffset) / double(n.z - 1), 0.0, 1.0);
            if (mOptions.interrupter && mOptions.interrupter->wasInterrupted(done)) {
                const std::string what = "run cancelled after chunk " + std::to_string(collected) + " of " +
                                         std::to_string(chunks);
                if (mOptions.resumable && !mLayout.singlePass) stopped(collected, what);
                throw Cancelled(what);
            }
            return flow::continue_msg();
        });
        // A serial node runs one message at a time but may pass its results on out of order;
        // a sequencer in front of every node restores chunk order, which the chained offsets
        // (chunk k after chunk k-1 of the same stage) and the ordered outputs rely on.
        std::vector<std::unique_ptr<flow::sequencer_node<Index>>> inOrder;
        for (std::size_t s = 0; s <= nodes.size(); ++s)
            inOrder.push_back(std::make_unique<flow::sequencer_node<Index>>(
                g, [](Index k) { return std::size_t(k); }));

        flow::make_edge(source, limiter);
        flow::make_edge(limiter, *inOrder[0]);
        for (std::size_t s = 0; s < nodes.size(); ++s) {
            flow::make_edge(*inOrder[s], *nodes[s]);
            flow::make_edge(*nodes[s], *inOrder[s + 1]);
        }
        flow::make_edge(*inOrder.back(), collect);
        flow::make_edge(collect, limiter.decrementer());
        if (mOptions.interrupter) mOptions.interrupter->start("main pass");
        source.activate();
        // An exception in any node cancels the graph and is rethrown here.
        g.wait_for_all();
    }

    /// The counts, the stages' seconds, and the sparse features of the candidates collected.
    void finishResults(Index chunks) {
        const Index3 n = mGeom.dims;
        mResult.nearIsosurface = nearCounts(0, n.z);
        mResult.counts = featureCounts(chunks);
        for (std::size_t s = 0; s < mLayout.stages.size(); ++s)
            mResult.stageSeconds[mLayout.stages[s].name] = mSeconds[s];
        mResult.stageSeconds["collect"] = mSeconds.back();
        if (!mLayout.singlePass) {
            if (mOptions.interrupter) mOptions.interrupter->start("sparsification");
            mResult.features = mOptions.candidatesOnly
                                   ? std::move(mCandidates)
                                   : sparsify(mCandidates, mParams.sparsify, mGeom.spacingMm);
        }
        mResult.valueRange = mRange;
        mResult.bricks = chunks * Index(tiles({{0, 0, 0}, {n.x, n.y, 1}}, mBrick.x, mBrick.y).size());
    }

    template <class F>
    void timed(std::size_t s, F&& f) {
        const auto t0 = Clock::now();
        f();
        mSeconds[s] += std::chrono::duration<double>(Clock::now() - t0).count();
    }

    const BandSpans* band() const { return mParams.bandLimited ? &mBand : nullptr; }

    /// Near-isosurface counts of vertex planes [z0, z1).
    NearIsosurfaceCounts nearCounts(Index z0, Index z1) const {
        NearIsosurfaceCounts sum;
        for (Index z = z0; z < z1; ++z) {
            const NearIsosurfaceCounts& c = mNearByPlane[static_cast<std::size_t>(z)];
            sum.vertices += c.vertices;
            sum.gradientsDefined += c.gradientsDefined;
            sum.findReliable += c.findReliable;
            sum.reliable += c.reliable;
        }
        return sum;
    }
    /// Feature counts of the feature stage's first `chunks` chunks.
    FeatureCounts featureCounts(Index chunks) const {
        FeatureCounts sum;
        for (Index k = 0; k < chunks; ++k) sum += mChunkCounts[static_cast<std::size_t>(k)];
        return sum;
    }
    /// A resumable run's stop after `collected` chunks: throws StreamStopped with what is done
    /// (cube planes below the feature stage's last delivered chunk), or returns when nothing is.
    void stopped(Index collected, const std::string& what) {
        const Index3 n = mGeom.dims;
        const Index lo = mOptions.ownedPlanes ? mOptions.ownedPlanes->first : 0;
        const Index hi = mOptions.ownedPlanes ? mOptions.ownedPlanes->second : n.z;
        const Index done = std::clamp<Index>(collected * mBrick.z - mLayout.featureOffset, lo, hi);
        if (done <= lo || done >= hi) return;  // nothing to keep, or nothing left to do
        StreamResult partial = mResult;
        partial.features = mCandidates;
        partial.nearIsosurface = nearCounts(lo, done);
        partial.counts = featureCounts(collected);
        {
            const std::lock_guard<std::mutex> lock(mRangeGuard);  // classify may be adding to it
            partial.valueRange = mRange;
        }
        throw StreamStopped(what, done + mGeom.indexBase.z, std::move(partial));
    }
    /// The part of a chunk (of vertices or cubes) whose results are this run's.
    Box owned(Box chunk) const {
        if (const auto& own = mOptions.ownedPlanes) {
            chunk.lo.z = std::max(chunk.lo.z, own->first);
            chunk.hi.z = std::max(chunk.lo.z, std::min(chunk.hi.z, own->second));
        }
        if (const auto& cols = mOptions.ownedColumns) {
            for (int d = 0; d < 2; ++d) {
                chunk.lo[d] = std::max(chunk.lo[d], cols->lo[d]);
                chunk.hi[d] = std::max(chunk.lo[d], std::min(chunk.hi[d], cols->hi[d]));
            }
        }
        return chunk;
    }
    /// Per-row flags of the band (RowFlag), when it is computed.
    const BoxArray<std::uint8_t>* rowFlags() const { return mParams.bandLimited ? &mRowNear : nullptr; }

    void stage(std::size_t s, Index k) {
        const Stage& st = mLayout.stages[s];
        const Index3 n = mGeom.dims;
        if (st.kind == StageKind::Feature) {
            features(k);
            return;
        }
        const Box chunk = chunkBox(k, mBrick.z, st.offset, n.z, n);
        if (st.kind == StageKind::Smooth) {  // its x, y passes run even when its z pass has no plane
            located(st.name, chunk, mGeom.indexBase, [&] { smooth(k, chunk); });
            return;
        }
        if (chunk.empty()) return;
        if (st.kind == StageKind::Read) {
            located(st.name, chunk, mGeom.indexBase, [&] { read(chunk); });
            return;
        }
        const std::vector<Box> t = tiles(chunk, mBrick.x, mBrick.y);
        const BoxView<W> scalars = mScalars.view();
        const BandRadii& radii = mLayout.radii;
        switch (st.kind) {
            case StageKind::CentralDifference:  // the single-pass baseline
                forTiles(t, st.name, mGeom.indexBase, [&](const Box& b) {
                    centralDifferencesInto(scalars, mGeom, b, mBaselineGradients);
                });
                break;
            case StageKind::Classify:
                forTiles(t, st.name, mGeom.indexBase, [&](const Box& b) {
                    classifyInto(scalars, mGeom, b, mParams.isovalue, mGradients.flags);
                    if (mOptions.findValueRange && !mLayout.smoothing.active()) {  // while in cache
                        const auto [lo, hi] = boxRange(scalars, b);
                        const std::lock_guard<std::mutex> lock(mRangeGuard);
                        mRange = mRange ? std::pair(std::min(mRange->first, lo),
                                                    std::max(mRange->second, hi))
                                        : std::pair(lo, hi);
                    }
                });
                if (mParams.bandLimited)
                    oneapi::tbb::parallel_for(chunk.lo.z, chunk.hi.z, [&](Index z) {
                        planeSpansInto(mGradients.flags, mGeom, z, mPlaneSpans, mRowNear);
                    });
                break;
            case StageKind::Gradient:
                // The band's z pass a plane at a time (a few words a row), then the normals
                // brick by brick.
                if (mParams.bandLimited) {
                    const int level = mBand.level(radii.normals);
                    for (Index z = chunk.lo.z; z < chunk.hi.z; ++z) {
                        bandSpansInto(mPlaneSpans, mGeom, z, mBand);
                        // Every read of normals stays in the normals' spans (each stage's
                        // radius is the next one's plus what it reads around a vertex).
                        mGradients.normal.placePlane(z, [&](Index y) {
                            const RowSpan& span = mBand.span(level, y, z);
                            return std::pair<Index, Index>(span.lo, span.hi);
                        });
                    }
                }
                forTiles(t, st.name, mGeom.indexBase, [&](const Box& b) {
                    computeNormalsInto(scalars, mGeom, b, mParams.minGradient, band(),
                                       radii.normals, mGradients);
                });
                break;
            case StageKind::Reliability:
                forTiles(t, st.name, mGeom.indexBase, [&](const Box& b) {
                    findReliableInto(mGradients, mGeom, b, mParams.reliable,
                                     ReliabilityTest::FindReliable, mMarks[0], band(),
                                     radii.findReliable);
                });
                for (Box mine = owned(chunk); mine.lo.z < mine.hi.z; ++mine.lo.z)  // per plane: a checkpoint's share
                    mNearByPlane[static_cast<std::size_t>(mine.lo.z)].findReliable += countReliableNear(
                        mGradients.flags, mMarks[0], {mine.lo, {mine.hi.x, mine.hi.y, mine.lo.z + 1}}, rowFlags());
                break;
            case StageKind::Extend: {
                // Extend iteration i reads marks i-1, writes marks i.
                const int i = static_cast<int>(s - mLayout.firstExtend()) + 1;
                forTiles(t, st.name, mGeom.indexBase, [&](const Box& b) {
                    extendReliableOnceInto(mGradients, mMarks[i - 1], mGeom, b, mParams.reliable,
                                           mMarks[i], band(), radii.extend(i));
                });
                break;
            }
            default: break;
        }
        if (st.kind != StageKind::CentralDifference && st.offset == mLayout.lastMarksOffset)
            finalMarks(chunk);
    }

    /// Where the reader's samples go: the scalar ring itself, or (smoothing) the raw ring.
    BoxArray<T>& readTarget() {
        if constexpr (std::is_same_v<T, W>) {
            return mLayout.smoothing.active() ? mRaw : mScalars;
        } else {
            return mRaw;
        }
    }

    /// Read a chunk straight into its ring: at most two runs of contiguous planes.
    void read(const Box& chunk) {
        BoxArray<T>& target = readTarget();
        const Index planes = target.ringPlanes();
        for (Index z = chunk.lo.z; z < chunk.hi.z;) {
            const Index slot = z % planes;
            const Index z1 = std::min(chunk.hi.z, z + (planes - slot));
            const Box run{{0, 0, z}, {chunk.hi.x, chunk.hi.y, z1}};
            mReader.readBox(run, target.data() + target.offset(run.lo));
            z = z1;
        }
    }

    /// The smooth stage for chunk k (covering `chunk`, R planes behind the reader's): the x
    /// and y passes of the planes chunk k read, then the z pass of the chunk's planes, whose
    /// last reads the newest xy plane. Planes in parallel; the raw samples' range, if asked
    /// for, from the planes as they are smoothed.
    void smooth(Index k, const Box& chunk) {
        const SmoothKernel& kernel = mLayout.smoothing;
        const Box raw = chunkBox(k, mBrick.z, 0, mGeom.dims.z, mGeom.dims);
        const BoxView<T> samples = mRaw.view();
        oneapi::tbb::parallel_for(raw.lo.z, raw.hi.z, [&](Index z) {
            thread_local std::vector<float> scratch;
            smoothPlaneXYInto(samples, mGeom, z, kernel, mSmoothXY, scratch);
            if (mOptions.findValueRange) {
                const auto [lo, hi] = boxRange(samples, {{0, 0, z}, {mGeom.dims.x, mGeom.dims.y, z + 1}});
                const std::lock_guard<std::mutex> lock(mRangeGuard);
                mRange = mRange ? std::pair(std::min(mRange->first, lo), std::max(mRange->second, hi))
                                : std::pair(lo, hi);
            }
        });
        if constexpr (std::is_same_v<W, float>) {
            if (chunk.empty()) return;
            const BoxView<float> xy = mSmoothXY.view();
            const Index rows = 8;  // blocks of rows: the z pass of every plane of the chunk
            oneapi::tbb::parallel_for(Index(0), (mGeom.dims.y + rows - 1) / rows, [&](Index b) {
                smoothPlanesZInto(xy, mGeom, chunk.lo.z, chunk.hi.z, b * rows,
                                  std::min(mGeom.dims.y, (b + 1) * rows), kernel, mScalars);
            });
        }
    }

    /// The last marks' chunk is final: count it and hand it, with the gradients recomputed
    /// from the scalars, to the gradients sink.
    void finalMarks(const Box& chunk) {
        const BoxArray<std::uint8_t>& marks = mMarks.back();
        markBitsInto(mGradients.flags, marks, chunk, mMarkBits, mParams.features.select.componentNearSurface);
        const Box mine = owned(chunk);
        for (Index z = mine.lo.z; z < mine.hi.z; ++z)
            for (Index y = mine.lo.y; y < mine.hi.y; ++y) {
                NearIsosurfaceCounts& c = mNearByPlane[static_cast<std::size_t>(z)];
                if (rowFlags() && !(mRowNear({0, y, z}) & kRowHasNear)) continue;
                const detail::RowNearCounts row =
                    detail::countNear(mGradients.flags.data() + mGradients.flags.offset({mine.lo.x, y, z}),
                                      marks.data() + marks.offset({mine.lo.x, y, z}), mine.hi.x - mine.lo.x);
                c.vertices += row.near;
                c.gradientsDefined += row.defined;
                c.reliable += row.marked;
            }
        if (!mSinks.gradients || mine.empty()) return;
        const std::size_t count = static_cast<std::size_t>(mine.count());
        std::vector<Vec3f> g(count);
        std::vector<std::uint8_t> r(count);
        const BoxView<W> scalars = mScalars.view();
        std::size_t i = 0;
        forEach(mine, [&](const Index3& p) { g[i++] = physicalGradient(scalars, mGeom, p); });
        gather(marks, mine, r.data());
        const Index3& base = mGeom.indexBase;
        mSinks.gradients({mine.lo + base, mine.hi + base}, g.data()->data(), r.data());
    }

    /// The feature stage of chunk k: each tile's vertices into its own list of the chunk's
    /// slot (kChunksInFlight slots, so the collect node reads chunk k's while the next chunk
    /// fills the other). The lists keep their memory from chunk to chunk: it is not faulted
    /// in again.
    void features(Index k) {
        const std::size_t slot = static_cast<std::size_t>(k % kChunksInFlight);
        const Box cubes = mGeom.cubeBox();
        const Box chunk = mFeatureChunks[slot] = owned(chunkBox(k, mBrick.z, mLayout.featureOffset, cubes.hi.z, cubes.hi));
        const std::vector<Box>& t = mFeatureTiles[slot] = tiles(chunk, mBrick.x, mBrick.y);
        std::vector<std::vector<IsoVertex>>& lists = mTileVertices[slot];
        if (lists.size() < t.size()) lists.resize(t.size());
        std::vector<FeatureCounts> counts(t.size());
        const BoxView<W> scalars = mScalars.view();
        oneapi::tbb::parallel_for(std::size_t(0), t.size(), [&](std::size_t i) {
            located("feature", t[i], mGeom.indexBase, [&] {
                if (k == mInjectFailureAtChunk && i == 0)
                    throw IoError("injected failure (testing aid --inject-failure)");
                lists[i].clear();
                appendIsoVertices(scalars, mMarkBits, mGeom, t[i], mParams.isovalue,
                                  mParams.features, counts[i], lists[i], rowFlags());
            });
        });
        for (std::size_t i = 0; i < t.size(); ++i) mChunkCounts[static_cast<std::size_t>(k)] += counts[i];
    }

    /// The vertices of the chunk in `slot` in global cube order (z, y, x), whatever the tiling,
    /// as runs f(first, count) of the tiles' lists. Each tile's vertices are in that order and
    /// the tiles come in (y, x) order, so a row of cubes (z, y) is the same row of each tile
    /// of its band of tiles, taken in x order; runs that follow each other in memory are joined
    /// (tiles of whole x rows: one run per tile and plane).
    template <class F>
    void inCubeOrder(std::size_t slot, F&& f) const {
        const std::vector<Box>& t = mFeatureTiles[slot];
        const std::vector<std::vector<IsoVertex>>& lists = mTileVertices[slot];
        const Box& chunk = mFeatureChunks[slot];
        std::vector<std::size_t> next(t.size(), 0);
        const Index3& base = mGeom.indexBase;  // vertices carry the reported grid's cubes
        const IsoVertex* run = nullptr;
        std::size_t runSize = 0;
        for (Index z = chunk.lo.z; z < chunk.hi.z; ++z)
            for (std::size_t band = 0; band < t.size();) {
                std::size_t bandEnd = band;
                while (bandEnd < t.size() && t[bandEnd].lo.y == t[band].lo.y) ++bandEnd;
                for (Index y = t[band].lo.y; y < t[band].hi.y; ++y)
                    for (std::size_t i = band; i < bandEnd; ++i) {
                        const std::vector<IsoVertex>& v = lists[i];
                        const std::size_t from = next[i];
                        while (next[i] < v.size() && v[next[i]].cube.z == z + base.z && v[next[i]].cube.y == y + base.y)
                            ++next[i];
                        if (next[i] == from) continue;
                        if (run && run + runSize == v.data() + from) {
                            runSize += next[i] - from;
                            continue;
                        }
                        if (runSize > 0) f(run, runSize);
                        run = v.data() + from;
                        runSize = next[i] - from;
                    }
                band = bandEnd;
            }
        if (runSize > 0) f(run, runSize);
        for (std::size_t i = 0; i < t.size(); ++i) SHARPCT_ASSERT(next[i] == lists[i].size());
    }

    /// The per-chunk sparsify node: stream the vertices out and keep the sharp candidates for
    /// the global pass. (A chunk cannot delete candidates on its own: whether one survives
    /// depends on better candidates in neighbouring chunks.)
    void collect(Index k) {
        if (mLayout.singlePass) return;
        inCubeOrder(static_cast<std::size_t>(k % kChunksInFlight), [&](const IsoVertex* v, std::size_t n) {
            if (mSinks.vertices) mSinks.vertices(v, n);
            for (std::size_t i = 0; i < n; ++i)
                if (v[i].type != VertexType::Smooth) mCandidates.push_back(v[i]);
        });
    }

    io::VolumeReader& mReader;
    const Parameters& mParams;
    const StreamOptions& mOptions;
    const StreamSinks& mSinks;
    const StageLayout& mLayout;
    GridGeometry mGeom;
    Index3 mBrick;
    Index mInjectFailureAtChunk;  // detail::EngineHooks
    StreamResult& mResult;

    BoxArray<W> mScalars;                        // what the stages after read / smooth read
    BoxArray<T> mRaw;                            // smoothing: the samples read
    BoxArray<float> mSmoothXY;                   // smoothing: planes smoothed in x and y
    GradientField mGradients;                    // flags and normals (no stored gradients)
    BandSpans mPlaneSpans, mBand;
    BoxArray<std::uint8_t> mRowNear;
    MarkBits mMarkBits;                          // the final marks as bits, for the selection
    std::vector<BoxArray<std::uint8_t>> mMarks;  // FINDRELIABLE, then each EXTEND iteration
    BoxArray<Vec3f> mBaselineGradients;          // single-pass baseline only
    // Per chunk in flight (feature -> collect): each tile's vertices, the tiles, the chunk's cubes.
    std::vector<std::vector<std::vector<IsoVertex>>> mTileVertices;
    std::vector<std::vector<Box>> mFeatureTiles;
    std::vector<Box> mFeatureChunks;
    std::vector<IsoVertex> mCandidates;
    std::vector<NearIsosurfaceCounts> mNearByPlane;  // per vertex plane (a checkpoint takes a prefix)
    std::vector<FeatureCounts> mChunkCounts;         // per feature-stage chunk
    std::vector<double> mSeconds;
    std::mutex mRangeGuard;                          // classify tiles merge their ranges
    std::optional<std::pair<double, double>> mRange;
};

}  // namespace

std::uint64_t streamingFootprint(const GridGeometry& geom, ScalarType type, Index chunkPlanes,
                                 const Parameters& params,
                                 const std::optional<io::GradientCompression>& gradients) {
    return detail::streamingFootprint(geom, type, chunkPlanes, params, gradients, false);
}

std::uint64_t detail::streamingFootprint(const GridGeometry& geom, ScalarType type, Index chunkPlanes,
                                         const Parameters& params,
                                         const std::optional<io::GradientCompression>& gradients,
                                         bool singlePass) {
    const StageLayout layout(params, singlePass);
    const std::uint64_t plane = static_cast<std::uint64_t>(geom.dims.x * geom.dims.y);
    // Rings, plus one chunk of gradients and marks gathered for the gradients sink, plus
    // what the gradients.h5 writer holds (chunk caches or compression batches).
    std::uint64_t bytes = layout.ringBytes(chunkPlanes, type, geom.dims.x, geom.dims.y);
    if (!singlePass) {  // the final marks as bits (MarkBits): 3 words per 64 vertices, a flag a row
        const int finalMarks = StageLayout::Marks0 + static_cast<int>(layout.marksArrays() - 1);
        const std::uint64_t rowBytes =
            3 * sizeof(std::uint64_t) * static_cast<std::uint64_t>(MarkBits::words(geom.dims.x)) + 1;
        bytes += static_cast<std::uint64_t>(layout.ringPlanes(finalMarks, chunkPlanes)) *
                 static_cast<std::uint64_t>(geom.dims.y) * rowBytes;
    }
    if (gradients && !singlePass)
        bytes += static_cast<std::uint64_t>(chunkPlanes) * plane * (sizeof(Vec3f) + 1) +
                 io::GradientH5Writer::memoryBytes(geom.dims, *gradients);
    return bytes;
}

Index streamHaloPlanes(const Parameters& params) {
    return StageLayout(params, false).featureOffset + 2;
}

Index streamHaloColumns(const Parameters& params) {
    const StageLayout layout(params, false);
    const Index xy = layout.smoothing.active()
                         ? std::max(layout.smoothing.radius(0), layout.smoothing.radius(1))
                         : 0;
    return layout.featureOffset - layout.smoothOffset + xy + 2;
}

Index3 chooseColumns(const io::VolumeInfo& info, const Parameters& params, const StreamOptions& options) {
    const GridGeometry& geom = info.geometry;
    const auto fits = [&](Index cx, Index cy) {
        io::VolumeInfo window = info;
        window.geometry.dims.x = cx;
        window.geometry.dims.y = cy;
        StreamOptions o = options;
        o.brick = {0, 0, 0};
        try {
            chooseBrick(window, params, o);
            return true;
        } catch (const ValueError&) {
            return false;
        }
    };
    if (fits(geom.dims.x, geom.dims.y)) return {0, 0, 0};
    const Index h = streamHaloColumns(params);
    for (Index c = (std::max(geom.dims.x, geom.dims.y) / 16) * 16; c >= 16; c -= 16)
        if (fits(std::min(geom.dims.x, c + 2 * h), std::min(geom.dims.y, c + 2 * h))) return {c, c, 0};
    try {
        chooseBrick(info, params, options);  // throws, naming what the whole cross-section needs
    } catch (const ValueError& e) {
        throw ValueError(std::string(e.what()) + "; columns of 16 x 16 vertices do not fit either");
    }
    return {0, 0, 0};
}

namespace {

/// A column's vertices in a scratch file, read back in order a row of cubes at a time.
class ColumnVertices {
public:
    ColumnVertices(const std::string& dir, const Box& own)
        : mOwn(own), mFile(detail::openScratch(dir, dir + "/vertices", "column scratch file")) {}
    ~ColumnVertices() {
        if (mFile) std::fclose(mFile);
    }
    ColumnVertices(const ColumnVertices&) = delete;
    ColumnVertices& operator=(const ColumnVertices&) = delete;

    const Box& own() const { return mOwn; }
    void write(const IsoVertex* v, std::size_t n) {
        if (n > 0 && std::fwrite(v, sizeof(IsoVertex), n, mFile) != n)
            throw IoError("column scratch file: cannot write (disk full?)");
    }
    void rewind() {
        if (std::fflush(mFile) != 0 || std::fseek(mFile, 0, SEEK_SET) != 0)
            throw IoError("column scratch file: cannot read back");
    }
    /// Appends this column's vertices of cube row (y, z) to out.
    void takeRow(Index y, Index z, std::vector<IsoVertex>& out) {
        for (;;) {
            if (mNext == mFilled) {
                if (mEnd) return;
                mFilled = std::fread(mBuffer.data(), sizeof(IsoVertex), mBuffer.size(), mFile);
                mNext = 0;
                mEnd = mFilled < mBuffer.size();
                if (mFilled == 0) return;
            }
            const IsoVertex& v = mBuffer[mNext];
            if (v.cube.z != z || v.cube.y != y) return;
            out.push_back(v);
            ++mNext;
        }
    }

private:
    Box mOwn;
    std::FILE* mFile;
    std::vector<IsoVertex> mBuffer = std::vector<IsoVertex>(4096);
    std::size_t mNext = 0, mFilled = 0;
    bool mEnd = false;
};

}  // namespace

StreamResult runStreamingColumns(const std::function<std::unique_ptr<io::VolumeReader>()>& open,
                                 const Parameters& params, const StreamOptions& options,
                                 const StreamSinks& sinks, const Index3& column,
                                 const std::string& scratchDir) {
    return detail::runStreamingColumns(open, params, options, sinks, column, scratchDir, {});
}

StreamResult detail::runStreamingColumns(const std::function<std::unique_ptr<io::VolumeReader>()>& open,
                                         const Parameters& params, const StreamOptions& options,
                                         const StreamSinks& sinks, const Index3& column,
                                         const std::string& scratchDir, const EngineHooks& hooks) {
    const io::VolumeInfo info = open()->info();
    const GridGeometry& geom = info.geometry;  // the reader's grid (a shard's window, say)
    const Index3 n = geom.dims;
    if (column.x < 1 || column.y < 1) throw ValueError(info.sourcePath + ": columns must be at least 1 x 1");
    const Index h = streamHaloColumns(params);
    std::vector<std::unique_ptr<ColumnVertices>> cols;
    StreamResult total;
    std::vector<IsoVertex> candidates;
    for (Index y0 = 0; y0 < n.y; y0 += column.y)
        for (Index x0 = 0; x0 < n.x; x0 += column.x) {
            const Box own{{x0, y0, 0}, {std::min(n.x, x0 + column.x), std::min(n.y, y0 + column.y), n.z}};
            const Box window{{std::max<Index>(0, x0 - h), std::max<Index>(0, y0 - h), 0},
                             {std::min(n.x, own.hi.x + h), std::min(n.y, own.hi.y + h), n.z}};
            std::unique_ptr<io::VolumeReader> reader = io::boxWindow(open(), window);
            StreamOptions o = options;
            o.ownedColumns = Box{own.lo - window.lo, own.hi - window.lo};
            o.candidatesOnly = true;
            o.resumable = false;
            auto col = std::make_unique<ColumnVertices>(scratchDir, own);
            StreamSinks s;
            s.gradients = sinks.gradients;  // boxes in the reported grid's indices already
            if (sinks.vertices) s.vertices = [&c = *col](const IsoVertex* v, std::size_t count) { c.write(v, count); };
            StreamResult r = runStreaming(*reader, params, o, s, hooks);
            candidates.insert(candidates.end(), r.features.begin(), r.features.end());
            total.counts += r.counts;
            total.nearIsosurface.vertices += r.nearIsosurface.vertices;
            total.nearIsosurface.gradientsDefined += r.nearIsosurface.gradientsDefined;
            total.nearIsosurface.findReliable += r.nearIsosurface.findReliable;
            total.nearIsosurface.reliable += r.nearIsosurface.reliable;
            for (const auto& [stage, sec] : r.stageSeconds) total.stageSeconds[stage] += sec;
            if (r.valueRange)
                total.valueRange = total.valueRange ? std::pair(std::min(total.valueRange->first, r.valueRange->first),
                                                                std::max(total.valueRange->second, r.valueRange->second))
                                                    : *r.valueRange;
            total.brick = r.brick;
            total.chunks += r.chunks;
            total.bricks += r.bricks;
            total.ringPlanes = std::max(total.ringPlanes, r.ringPlanes);
            total.estimatedBytes = std::max(total.estimatedBytes, r.estimatedBytes);
            total.bytesRead += reader->bytesRead();
            ++total.columns;
            cols.push_back(std::move(col));
        }
    // Global cube order (z, y, x): a row of cubes is the same row of each column of its band
    // of columns, taken in x order (each column's file is in its own cube order).
    if (sinks.vertices) {
        for (auto& c : cols) c->rewind();
        std::vector<IsoVertex> row;
        const Index3 base = geom.indexBase;
        for (Index z = 0; z + 1 < n.z; ++z) {
            for (std::size_t band = 0; band < cols.size();) {
                std::size_t end = band;
                while (end < cols.size() && cols[end]->own().lo.y == cols[band]->own().lo.y) ++end;
                row.clear();
                for (Index y = cols[band]->own().lo.y; y < cols[band]->own().hi.y; ++y)
                    for (std::size_t i = band; i < end; ++i) cols[i]->takeRow(y + base.y, z + base.z, row);
                if (!row.empty()) sinks.vertices(row.data(), row.size());
                band = end;
            }
        }
    }
    if (options.interrupter) options.interrupter->start("sparsification");
    std::sort(candidates.begin(), candidates.end(), [](const IsoVertex& a, const IsoVertex& b) {
        return std::tie(a.cube.z, a.cube.y, a.cube.x) < std::tie(b.cube.z, b.cube.y, b.cube.x);
    });
    total.features = options.candidatesOnly ? std::move(candidates)
                                            : sparsify(candidates, params.sparsify, geom.spacingMm);
    return total;
}

std::uint64_t defaultMemoryLimit() {
    const long pages = ::sysconf(_SC_PHYS_PAGES), pageSize = ::sysconf(_SC_PAGE_SIZE);
    if (pages <= 0 || pageSize <= 0) return 4ull << 30;
    return static_cast<std::uint64_t>(pages) * static_cast<std::uint64_t>(pageSize) / 2;
}

Index3 chooseBrick(const io::VolumeInfo& info, const Parameters& params,
                   const StreamOptions& options) {
    return detail::chooseBrick(info, params, options, {});
}

Index3 detail::chooseBrick(const io::VolumeInfo& info, const Parameters& params, const StreamOptions& options,
                           const EngineHooks& hooks) {
    const GridGeometry& geom = info.geometry;
    const StageLayout layout(params, hooks.singlePass);
    Index3 brick = options.brick;
    // Default tiles are whole x rows, 16 rows deep: the row kernels (band scans, FINDRELIABLE's
    // vector runs) then see the longest runs, and a chunk still splits into many tasks.
    brick.x = brick.x > 0 ? brick.x : geom.dims.x;
    brick.y = brick.y > 0 ? brick.y : kDefaultTileRows;
    const std::uint64_t total = options.memoryLimitBytes ? options.memoryLimitBytes : defaultMemoryLimit();
    // The limit caps the whole process: keep room for code, libraries, I/O buffers and caches.
    const std::uint64_t limit = total > kReservedBytes ? total - kReservedBytes : 0;
    if (brick.z <= 0) {
        // The thickest chunk whose largest ring has at most kMaxAutoRingPlanes planes and
        // whose footprint fits the limit. Thicker chunks buy little (per-chunk overhead is a
        // few task spawns) and cost memory, so the default stays modest even with a large limit.
        for (Index bz = 128; bz >= 1 && brick.z <= 0; --bz)
            if (layout.largestRingPlanes(bz) <= kMaxAutoRingPlanes &&
                streamingFootprint(geom, info.type, bz, params, options.gradients,
                                   hooks.singlePass) <= limit)
                brick.z = bz;
        if (brick.z <= 0) brick.z = 1;  // too small: reported below
    }
    const std::uint64_t need = streamingFootprint(geom, info.type, brick.z, params,
                                                  options.gradients, hooks.singlePass);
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
    return detail::runStreaming(reader, params, options, sinks, {});
}

StreamResult detail::runStreaming(io::VolumeReader& reader, const Parameters& params, const StreamOptions& options,
                                  const StreamSinks& sinks, const EngineHooks& hooks) {
    const io::VolumeInfo& info = reader.info();
    const GridGeometry& geom = info.geometry;
    if (geom.dims.x < 2 || geom.dims.y < 2 || geom.dims.z < 2)
        throw FormatError(info.sourcePath + ": needs at least 2 samples per axis");
    if (const auto& own = options.ownedPlanes; own && !(0 <= own->first && own->first < own->second &&
                                                      own->second <= geom.dims.z))
        throw ValueError(info.sourcePath + ": owned planes [" + std::to_string(own->first) + ", " +
                         std::to_string(own->second) + ") are not planes of the grid");
    const StageLayout layout(params, hooks.singlePass);
    StreamResult result;
    const Index3 brick = chooseBrick(info, params, options, hooks);
    result.brick = brick;
    result.estimatedBytes = streamingFootprint(geom, info.type, brick.z, params,
                                               options.gradients, hooks.singlePass);
    const Index fail = hooks.injectFailureAtChunk;
    visitScalarType(info.type, [&](auto tag) {
        using T = decltype(tag);
        if (layout.smoothing.active())
            Engine<T, float>(reader, params, options, sinks, layout, brick, fail, result).run();
        else
            Engine<T, T>(reader, params, options, sinks, layout, brick, fail, result).run();
        return 0;
    });
    return result;
}

}  // namespace sharpct
