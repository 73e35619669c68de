#include "sharpct/stats.hpp"

#include "sharpct/detail/page_buffer.hpp"
#include "sharpct/detail/vector_clones.hpp"
#include "sharpct/error.hpp"

#include <tbb/blocked_range.h>
#include <tbb/enumerable_thread_specific.h>
#include <tbb/parallel_for.h>
#include <tbb/parallel_reduce.h>
#include <tbb/task_arena.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstring>
#include <exception>
#include <limits>
#include <mutex>
#include <string>
#include <type_traits>

namespace sharpct {

namespace {

// Eight independent lanes (a single running double sum would be one long dependency chain).
// NaN or infinity makes the sum non-finite, which sends the block through an exact check.
template <class T>
SHARPCT_VECTOR_CLONES SampleRange laneRange(const T* p, std::size_t n) {
    constexpr std::size_t kLanes = 8;
    T lo[kLanes], hi[kLanes];
    double sum[kLanes] = {};
    for (std::size_t j = 0; j < kLanes; ++j) lo[j] = hi[j] = p[0];
    std::size_t i = 0;
    for (; i + kLanes <= n; i += kLanes)
        for (std::size_t j = 0; j < kLanes; ++j) {
            const T v = p[i + j];
            lo[j] = v < lo[j] ? v : lo[j];
            hi[j] = v > hi[j] ? v : hi[j];
            sum[j] += static_cast<double>(v);
        }
    for (; i < n; ++i) {
        lo[0] = p[i] < lo[0] ? p[i] : lo[0];
        hi[0] = p[i] > hi[0] ? p[i] : hi[0];
        sum[0] += static_cast<double>(p[i]);
    }
    SampleRange r;
    for (std::size_t j = 0; j < kLanes; ++j) {
        r.lo = std::min(r.lo, static_cast<double>(lo[j]));
        r.hi = std::max(r.hi, static_cast<double>(hi[j]));
        r.sum += sum[j];
    }
    if constexpr (std::is_floating_point_v<T>) {
        if (!std::isfinite(r.sum)) {  // a NaN or infinity (or a sum beyond double): look
            for (std::size_t k = 0; k < n; ++k)
                if (!std::isfinite(p[k])) {
                    r.nonFinite = true;
                    return r;  // the caller rejects the volume anyway
                }
        }
    }
    return r;
}

/// Min and max of finite samples in 32-byte vectors (GCC's vector extension): the lane loop
/// above is not vectorised for min and max alone (GCC 12 keeps its lanes on the stack), and
/// this is what the one-pass runs compute over every sample.
template <class T>
SHARPCT_VECTOR_CLONES SampleRange vectorMinMax(const T* p, std::size_t n) {
    constexpr std::size_t kLanes = 32 / sizeof(T);
    typedef T Vector __attribute__((vector_size(32)));
    SampleRange r;
    std::size_t i = 0;
    if (n >= kLanes) {
        Vector lo, hi;
        std::memcpy(&lo, p, sizeof lo);
        hi = lo;
        for (i = kLanes; i + kLanes <= n; i += kLanes) {
            Vector v;
            std::memcpy(&v, p + i, sizeof v);
            lo = v < lo ? v : lo;
            hi = v > hi ? v : hi;
        }
        for (std::size_t j = 0; j < kLanes; ++j) {
            r.lo = std::min(r.lo, static_cast<double>(lo[j]));
            r.hi = std::max(r.hi, static_cast<double>(hi[j]));
        }
    }
    for (; i < n; ++i) {
        r.lo = std::min(r.lo, static_cast<double>(p[i]));
        r.hi = std::max(r.hi, static_cast<double>(p[i]));
    }
    return r;
}

}  // namespace

template <class T>
SampleRange sampleRange(const T* p, std::size_t n) {
    return laneRange(p, n);
}

template <class T>
SampleRange sampleMinMax(const T* p, std::size_t n) {
    return vectorMinMax(p, n);
}

#define SHARPCT_INSTANTIATE(T)                                             \
    template SampleRange sampleRange<T>(const T*, std::size_t);            \
    template SampleRange sampleMinMax<T>(const T*, std::size_t);
SHARPCT_FOR_EACH_SCALAR_TYPE(SHARPCT_INSTANTIATE)
#undef SHARPCT_INSTANTIATE

namespace {

// Samples per task: large enough that the per-task histogram (a few KiB) is noise.
constexpr std::size_t kGrainSamples = std::size_t{1} << 16;
// Peak rule constants; see the file comment of stats.hpp.
constexpr double kValleyFraction = 0.5;
constexpr double kMinPeakMassFraction = 2e-3;
constexpr double kMinPeakMassSamples = 64.0;
constexpr double kPeakSignificance = 4.0;

/// Without the sum the samples must be finite (a reader's, which checks them).
template <bool kWithSum, class T>
SampleRange valueRange(const T* p, std::size_t n) {
    return tbb::parallel_reduce(
        tbb::blocked_range<std::size_t>(0, n, kGrainSamples), SampleRange{},
        [p](const tbb::blocked_range<std::size_t>& r, SampleRange acc) {
            const SampleRange part = kWithSum ? laneRange(p + r.begin(), r.size())
                                              : vectorMinMax(p + r.begin(), r.size());
            acc.lo = std::min(acc.lo, part.lo);
            acc.hi = std::max(acc.hi, part.hi);
            acc.sum += part.sum;
            acc.nonFinite = acc.nonFinite || part.nonFinite;
            return acc;
        },
        [](SampleRange a, const SampleRange& b) {
            a.lo = std::min(a.lo, b.lo);
            a.hi = std::max(a.hi, b.hi);
            a.sum += b.sum;
            a.nonFinite = a.nonFinite || b.nonFinite;
            return a;
        });
}

using Histogram = std::vector<std::uint64_t>;

// binOf maps a sample to its bin; it is a small functor so that the loop stays in T.
template <class T, class BinOf>
Histogram histogram(const T* p, std::size_t n, std::size_t bins, BinOf binOf) {
    return tbb::parallel_reduce(
        tbb::blocked_range<std::size_t>(0, n, kGrainSamples), Histogram(bins, 0),
        [&](const tbb::blocked_range<std::size_t>& r, Histogram h) {
            for (std::size_t i = r.begin(); i < r.end(); ++i) ++h[binOf(p[i])];
            return h;
        },
        [](Histogram a, const Histogram& b) {
            for (std::size_t i = 0; i < a.size(); ++i) a[i] += b[i];
            return a;
        });
}

// Centred moving average, truncated (not zero-padded) at the ends so that a peak sitting on
// the first or last bin keeps its height.
std::vector<double> smooth(const Histogram& h, std::size_t radius) {
    const std::size_t n = h.size();
    std::vector<double> s(n, 0.0);
    for (std::size_t i = 0; i < n; ++i) {
        const std::size_t lo = i >= radius ? i - radius : 0;
        const std::size_t hi = std::min(n - 1, i + radius);
        double sum = 0.0;
        for (std::size_t j = lo; j <= hi; ++j) sum += static_cast<double>(h[j]);
        s[i] = sum / static_cast<double>(hi - lo + 1);
    }
    return s;
}

// Samples under the peak at bin p: the raw counts of the contiguous bins around p where the
// smoothed histogram stays between half the peak's height and the peak's height, never past
// the valley bin v that separates p from the main peak. Counting mass rather than height is
// what tells a real (if low and wide) material peak from a bump of a handful of voxels in a
// sparse tail, whose smoothed height can pass the valley test; the bounds keep the count from
// climbing the flank of a neighbouring, higher peak.
double peakMass(const Histogram& h, const std::vector<double>& s, std::size_t p, std::size_t v) {
    const double half = 0.5 * s[p];
    const auto inside = [&](std::size_t i) { return s[i] >= half && s[i] <= s[p]; };
    const std::size_t loBound = v < p ? v : 0;
    const std::size_t hiBound = v > p ? v : s.size() - 1;
    std::size_t lo = p, hi = p;
    while (lo > loBound && inside(lo - 1)) --lo;
    while (hi < hiBound && inside(hi + 1)) ++hi;
    double mass = 0.0;
    for (std::size_t i = lo; i <= hi; ++i) mass += static_cast<double>(h[i]);
    return mass;
}

void findPeaks(VolumeStats& st) {
    const std::size_t n = st.histogram.size();
    const std::size_t radius = std::max<std::size_t>(1, n / 128);
    const std::vector<double> s = smooth(st.histogram, radius);

    const std::size_t first =
        static_cast<std::size_t>(std::max_element(s.begin(), s.end()) - s.begin());
    const std::size_t minSeparation = std::max<std::size_t>(2 * radius + 1, n / 32);
    const double minMass =
        std::max(kMinPeakMassFraction * static_cast<double>(st.sampleCount), kMinPeakMassSamples);

    std::size_t second = n;  // none yet
    for (std::size_t i = 0; i < n; ++i) {
        // Local maximum; on a flat top only the leftmost bin counts.
        const bool risesFromLeft = i == 0 || s[i] > s[i - 1];
        const bool notBelowRight = i + 1 == n || s[i] >= s[i + 1];
        if (!risesFromLeft || !notBelowRight || i == first) continue;
        const std::size_t dist = i > first ? i - first : first - i;
        if (dist < minSeparation) continue;
        const std::size_t a = std::min(i, first), b = std::max(i, first);
        const auto valleyAt = std::min_element(s.begin() + static_cast<std::ptrdiff_t>(a),
                                               s.begin() + static_cast<std::ptrdiff_t>(b) + 1);
        if (*valleyAt > kValleyFraction * std::min(s[i], s[first])) continue;
        // Poisson noise of a (2r+1)-bin average of counts near s[i] is sqrt(s[i] / (2r+1)):
        // the peak must stand that many sigmas above its valley to count.
        const double noise = std::sqrt(s[i] / static_cast<double>(2 * radius + 1));
        if (s[i] - *valleyAt < kPeakSignificance * noise) continue;
        const auto valley = static_cast<std::size_t>(valleyAt - s.begin());
        if (peakMass(st.histogram, s, i, valley) < minMass) continue;
        if (second == n || s[i] > s[second]) second = i;
    }

    if (second == n) {
        st.peaks = {st.binCentre(first)};
        st.iso50 = 0.5 * (st.minValue + st.maxValue);
        st.bimodal = false;
        return;
    }
    const double p1 = st.binCentre(std::min(first, second));
    const double p2 = st.binCentre(std::max(first, second));
    st.peaks = {p1, p2};
    st.iso50 = 0.5 * (p1 + p2);
    st.bimodal = true;
}

/// Counts of every sample value of an 8- or 16-bit integer type (index v - min(T)), per
/// thread then summed: integer counts, so the result never depends on the threads.
template <class T>
class ValueCounts {
public:
    static constexpr std::size_t kValues = std::size_t{1} << (8 * sizeof(T));
    void add(const T* p, std::size_t n) {
        tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, kGrainSamples),
                          [&](const tbb::blocked_range<std::size_t>& r) {
                              Histogram& h = mLocal.local();
                              if (h.empty()) h.assign(kValues, 0);
                              for (std::size_t i = r.begin(); i < r.end(); ++i)
                                  ++h[static_cast<std::size_t>(static_cast<std::int64_t>(p[i]) - kMin)];
                          });
    }
    Histogram total() {
        Histogram t(kValues, 0);
        for (const Histogram& h : mLocal)
            for (std::size_t i = 0; i < h.size(); ++i) t[i] += h[i];
        return t;
    }
    static constexpr std::int64_t kMin = std::numeric_limits<T>::min();

private:
    tbb::enumerable_thread_specific<Histogram> mLocal;
};

/// 8/16-bit samples: one pass counting every value gives the range, the (exact) mean and any
/// binning of whole values, so the volume is read once instead of twice.
template <class T, class ForEachSlab>
VolumeStats smallIntegerStats(ForEachSlab&& forEachSlab, std::size_t bins) {
    std::uint64_t n = 0;
    ValueCounts<T> counts;
    forEachSlab([&](const T* p, std::size_t count) { counts.add(p, count); });
    const Histogram perValue = counts.total();
    std::int64_t lo = -1, hi = -1, sum = 0;
    for (std::size_t i = 0; i < perValue.size(); ++i) {
        if (!perValue[i]) continue;
        const std::int64_t v = static_cast<std::int64_t>(i) + ValueCounts<T>::kMin;
        if (n == 0) lo = v;
        hi = v;
        n += perValue[i];
        sum += v * static_cast<std::int64_t>(perValue[i]);
    }
    VolumeStats st;
    st.minValue = static_cast<double>(lo);
    st.maxValue = static_cast<double>(hi);
    st.sampleCount = n;
    st.meanValue = static_cast<double>(sum) / static_cast<double>(n);
    const auto range = static_cast<std::uint64_t>(hi - lo + 1);
    const std::uint64_t width = (range + bins - 1) / bins;
    const std::size_t nBins = static_cast<std::size_t>((range + width - 1) / width);
    st.binWidth = static_cast<double>(width);
    st.binLow = st.minValue - 0.5;
    st.histogram.assign(nBins, 0);
    for (std::int64_t v = lo; v <= hi; ++v)
        st.histogram[static_cast<std::size_t>(static_cast<std::uint64_t>(v - lo) / width)] +=
            perValue[static_cast<std::size_t>(v - ValueCounts<T>::kMin)];
    findPeaks(st);
    return st;
}

/// Statistics of samples delivered slab by slab: forEachSlab(f) calls f(const T*, n) for each
/// slab, possibly from several threads at once. Two passes (range, then histogram; 8/16-bit
/// samples one, smallIntegerStats); every result is a min, max or integer count, so the slab
/// sizes never change it.
template <class T, class ForEachSlab>
VolumeStats statsKernel(ForEachSlab&& forEachSlab, std::size_t bins, const std::string& source,
                        bool withHistogram = true) {
    SampleRange r;
    std::uint64_t n = 0;
    if constexpr (std::is_integral_v<T> && sizeof(T) <= 2) {
        return smallIntegerStats<T>(forEachSlab, bins);
    }
    std::mutex merge;  // forEachSlab may hand slabs over from several threads at once
    // Range only: no sum, so no mean. Only reader passes ask for that, and readers hand out
    // finite samples; the sum's conversions made up most of the kernel's work.
    forEachSlab([&](const T* p, std::size_t count) {
        const SampleRange part =
            withHistogram ? valueRange<true>(p, count) : valueRange<false>(p, count);
        const std::lock_guard<std::mutex> lock(merge);
        r.lo = std::min(r.lo, part.lo);
        r.hi = std::max(r.hi, part.hi);
        r.sum += part.sum;
        r.nonFinite = r.nonFinite || part.nonFinite;
        n += count;
    });
    if (r.nonFinite)
        throw ValueError("computeStats: volume '" + source + "' holds NaN or infinite samples");

    VolumeStats st;
    st.minValue = r.lo;
    st.maxValue = r.hi;
    st.sampleCount = n;
    st.meanValue =
        withHistogram ? r.sum / static_cast<double>(n) : std::numeric_limits<double>::quiet_NaN();
    if (!withHistogram) {  // range only: no second pass
        st.iso50 = 0.5 * (st.minValue + st.maxValue);
        return st;
    }

    auto accumulate = [&](std::size_t nBins, auto binOf) {
        Histogram total(nBins, 0);
        forEachSlab([&](const T* p, std::size_t count) {
            const Histogram part = histogram(p, count, nBins, binOf);
            const std::lock_guard<std::mutex> lock(merge);
            for (std::size_t i = 0; i < nBins; ++i) total[i] += part[i];
        });
        return total;
    };
    if constexpr (std::is_integral_v<T>) {
        // Integer samples: whole sample values per bin, so a bin never catches one value more
        // than its neighbour (which would put a comb on the histogram and fake peaks).
        const auto lo = static_cast<std::int64_t>(r.lo);
        const auto range = static_cast<std::uint64_t>(static_cast<std::int64_t>(r.hi) - lo + 1);
        const std::uint64_t width = (range + bins - 1) / bins;
        const std::size_t nBins = static_cast<std::size_t>((range + width - 1) / width);
        st.binWidth = static_cast<double>(width);
        st.binLow = r.lo - 0.5;
        st.histogram = accumulate(nBins, [lo, width](T v) {
            return static_cast<std::size_t>(
                static_cast<std::uint64_t>(static_cast<std::int64_t>(v) - lo) / width);
        });
    } else if (r.hi > r.lo) {
        double width = (r.hi - r.lo) / static_cast<double>(bins);
        if (!std::isfinite(width))  // range overflows: split before subtracting
            width = r.hi / static_cast<double>(bins) - r.lo / static_cast<double>(bins);
        st.binWidth = width;
        st.binLow = r.lo;
        const double lo = r.lo, inv = 1.0 / width;
        const std::size_t last = bins - 1;
        st.histogram = accumulate(bins, [lo, inv, last](T v) {
            const double b = (static_cast<double>(v) - lo) * inv;
            return std::min(static_cast<std::size_t>(b), last);
        });
    } else {
        st.binLow = r.lo;
        st.binWidth = 0.0;
        st.histogram = {n};
    }
    findPeaks(st);
    return st;
}

}  // namespace

VolumeStats computeStats(const Volume& volume, int bins) {
    if (volume.empty()) throw ValueError("computeStats: the volume is empty");
    if (volume.components() != 1)
        throw ValueError("computeStats: expected a scalar volume (1 component), found " +
                         std::to_string(volume.components()) + " components");
    if (bins < 2) throw ValueError("computeStats: bins must be at least 2, found " +
                                   std::to_string(bins));
    return visitScalarType(volume.scalarType(), [&](auto tag) {
        using T = decltype(tag);
        auto wholeVolume = [&](auto&& f) { f(volume.data<T>(), volume.byteCount() / sizeof(T)); };
        return statsKernel<T>(wholeVolume, static_cast<std::size_t>(bins), volume.sourcePath);
    });
}

VolumeStats computeRange(io::VolumeReader& reader, Index slabPlanes) {
    return computeStats(reader, slabPlanes, 256, false);
}

namespace {

/// The checks both reader passes make; returns the slab thickness clamped to [1, nz].
Index checkedSlabPlanes(const io::VolumeInfo& info, Index slabPlanes, int bins) {
    if (info.geometry.vertexCount() <= 0) throw ValueError("computeStats: the volume is empty");
    if (bins < 2) throw ValueError("computeStats: bins must be at least 2, found " +
                                   std::to_string(bins));
    return std::max<Index>(1, std::min(slabPlanes, info.geometry.dims.z));
}

/// Reads each of `boxes` and calls f(samples, count) on it (from several threads at once when
/// `parallel`), with one reader and one buffer per thread: the first thread takes `first`,
/// the others open their own. Every box is read; the error reported is the lowest box's,
/// whatever the scheduling (the same message as a sequential pass). Adds what the readers
/// read to bytesRead.
template <class T, class F>
void readBoxesOnThreads(std::unique_ptr<io::VolumeReader> first,
                        const std::function<std::unique_ptr<io::VolumeReader>()>& open,
                        const std::vector<Box>& boxes, bool parallel, F&& f,
                        std::uint64_t& bytesRead) {
    struct Local {
        std::unique_ptr<io::VolumeReader> reader;
        detail::PageBuffer<T> buffer;  // zeroed huge pages: no 4 KiB first-touch faults
    };
    Index largest = 0;
    for (const Box& b : boxes) largest = std::max(largest, b.count());
    std::mutex guard;
    std::vector<std::unique_ptr<Local>> locals;
    tbb::enumerable_thread_specific<Local*> mine(nullptr);
    std::size_t failed = boxes.size();
    std::exception_ptr failure;
    auto readOne = [&](std::size_t k) {
        try {
            Local*& l = mine.local();
            if (!l) {
                const std::lock_guard<std::mutex> lock(guard);
                locals.push_back(std::make_unique<Local>());
                l = locals.back().get();
                l->reader = first ? std::move(first) : open();
                l->buffer = detail::PageBuffer<T>(static_cast<std::size_t>(largest), T{});
            }
            l->reader->readBox(boxes[k], l->buffer.data());
            f(l->buffer.data(), static_cast<std::size_t>(boxes[k].count()));
        } catch (...) {
            const std::lock_guard<std::mutex> lock(guard);
            if (k < failed) {
                failed = k;
                failure = std::current_exception();
            }
        }
    };
    if (parallel)
        tbb::parallel_for(std::size_t(0), boxes.size(), readOne);
    else
        for (std::size_t k = 0; k < boxes.size(); ++k) readOne(k);
    for (const auto& l : locals) bytesRead += l->reader->bytesRead();
    if (failure) std::rethrow_exception(failure);
}

}  // namespace

VolumeStats computeStatsParallel(const std::function<std::unique_ptr<io::VolumeReader>()>& open,
                                 Index slabPlanes, int bins, bool withHistogram,
                                 std::uint64_t& bytesRead) {
    std::unique_ptr<io::VolumeReader> first = open();
    const io::VolumeInfo info = first->info();
    const Index3 n = info.geometry.dims;
    slabPlanes = checkedSlabPlanes(info, slabPlanes, bins);
    const Index slabCount = (n.z + slabPlanes - 1) / slabPlanes;
    bytesRead = 0;
    std::vector<Box> boxes;
    for (Index k = 0; k < slabCount; ++k) {
        const Index z = k * slabPlanes;
        boxes.push_back({{0, 0, z}, {n.x, n.y, std::min(z + slabPlanes, n.z)}});
    }
    return visitScalarType(info.type, [&](auto tag) {
        using T = decltype(tag);
        auto slabs = [&](auto&& f) {
            readBoxesOnThreads<T>(std::move(first), open, boxes, true, f, bytesRead);
        };
        return statsKernel<T>(slabs, static_cast<std::size_t>(bins), info.sourcePath, withHistogram);
    });
}

std::vector<Index> rangeSamplePlanes(Index nz) {
    std::vector<Index> planes;
    if (nz <= kRangeSamplePlanes) {
        for (Index z = 0; z < nz; ++z) planes.push_back(z);
        return planes;
    }
    for (Index i = 0; i < kRangeSamplePlanes; ++i)
        planes.push_back((2 * i + 1) * nz / (2 * kRangeSamplePlanes));
    return planes;
}

namespace {

float medianOf(std::vector<float>& v) {
    const auto mid = v.begin() + static_cast<std::ptrdiff_t>(v.size() / 2);
    std::nth_element(v.begin(), mid, v.end());
    return *mid;
}

/// What one plane gives SampledPlanes, along x (rows) and y (columns): the profile-curvature
/// ratios and first differences at the samples one step off each bipolar edge (where the
/// first difference is not zero), and the second differences away from the isosurface (every
/// eighth sample of the rows, enough for a median).
struct PlaneProfiles {
    std::vector<float> ratios, steps, flat;
    void append(const PlaneProfiles& o) {
        ratios.insert(ratios.end(), o.ratios.begin(), o.ratios.end());
        steps.insert(steps.end(), o.steps.begin(), o.steps.end());
        flat.insert(flat.end(), o.flat.begin(), o.flat.end());
    }
};

/// The profile samples of one line: values f(i) = at(i) for i in [0, length).
template <class At>
void lineProfiles(Index length, At&& at, double iso, bool withFlat, PlaneProfiles& out) {
    for (Index i = 2; i + 3 < length; ++i) {
        const bool below = at(i) < iso;
        if (below != (at(i + 1) < iso)) {
            for (const Index q : {i - 1, i + 2}) {
                const double d1 = 0.5 * (at(q + 1) - at(q - 1));
                const double d2 = at(q + 1) - 2.0 * at(q) + at(q - 1);
                if (d1 == 0.0) continue;
                out.ratios.push_back(static_cast<float>(std::fabs(d2) / std::fabs(d1)));
                out.steps.push_back(static_cast<float>(std::fabs(d1)));
            }
        } else if (withFlat && i % 8 == 0 && below == (at(i - 2) < iso) && below == (at(i - 1) < iso) &&
                   below == (at(i + 2) < iso)) {
            out.flat.push_back(static_cast<float>(std::fabs(at(i + 1) - 2.0 * at(i) + at(i - 1))));
        }
    }
}

/// Every kProfileLineStep-th row and column of a plane is profiled: the medians need
/// thousands of samples, not millions.
constexpr Index kProfileLineStep = 4;

template <class T>
void profiles(const T* plane, Index nx, Index ny, double iso, PlaneProfiles& out) {
    // Rows, then columns through a gathered copy (the plane's columns are strided).
    for (Index y = 0; y < ny; y += kProfileLineStep) {
        const T* f = plane + y * nx;
        lineProfiles(nx, [f](Index i) { return static_cast<double>(f[i]); }, iso, true, out);
    }
    const Index columns = (nx + kProfileLineStep - 1) / kProfileLineStep;
    std::vector<double> block(static_cast<std::size_t>(64 * ny));
    for (Index c0 = 0; c0 < columns; c0 += 64) {
        const Index c1 = std::min(columns, c0 + 64);
        for (Index y = 0; y < ny; ++y)
            for (Index c = c0; c < c1; ++c)
                block[static_cast<std::size_t>((c - c0) * ny + y)] = static_cast<double>(plane[y * nx + c * kProfileLineStep]);
        for (Index c = c0; c < c1; ++c) {
            const double* col = block.data() + (c - c0) * ny;
            lineProfiles(ny, [col](Index i) { return col[i]; }, iso, false, out);
        }
    }
}

/// What one plane pair gives SampledPlanes' axis blur: n_z^2 and sigma_n^2 (mm^2) of its
/// samples (see the field's comment).
struct BlurSamples {
    std::vector<float> nz2, sigma2;
    void append(const BlurSamples& o) {
        nz2.insert(nz2.end(), o.nz2.begin(), o.nz2.end());
        sigma2.insert(sigma2.end(), o.sigma2.begin(), o.sigma2.end());
    }
};

/// Phi^-1(u) for u in [0.04, 0.96]: the central rational function of Acklam's approximation
/// (relative error below 1.2e-9 for u in [0.02425, 0.97575]).
double inverseNormal(double u) {
    const double q = u - 0.5, r = q * q;
    return (((((-3.969683028665376e+01 * r + 2.209460984245205e+02) * r - 2.759285104469687e+02) * r +
              1.383577518672690e+02) * r - 3.066479806614716e+01) * r + 2.506628277459239e+00) * q /
           (((((-5.447609879822406e+01 * r + 1.615858368580409e+02) * r - 1.556989798598866e+02) * r +
              6.680131188771972e+01) * r - 1.328068155288572e+01) * r + 1.0);
}

/// t = Phi^-1(u) of one row's samples between the levels lo and hi, NaN outside [0.04, 0.96].
template <class T>
void rowOfT(const T* f, Index nx, double lo, double hi, std::vector<double>& t) {
    for (Index x = 0; x < nx; ++x) {
        const double u = (static_cast<double>(f[x]) - lo) / (hi - lo);
        t[static_cast<std::size_t>(x)] = u >= 0.04 && u <= 0.96 ? inverseNormal(u) : std::nan("");
    }
}

/// The blur samples of `plane` (every kProfileLineStep-th row, or fewer) with its next row and the
/// same row of `next`, the plane after it; levels from some 16 384 samples of the plane.
template <class T>
void blurSamples(const T* plane, const T* next, Index nx, Index ny, const Vec3d& h, double iso, BlurSamples& out) {
    std::vector<float> below, above;
    const auto size = static_cast<std::size_t>(nx * ny);
    for (std::size_t i = 0; i < size; i += std::max<std::size_t>(1, size / 16384))
        (static_cast<double>(plane[i]) < iso ? below : above).push_back(static_cast<float>(plane[i]));
    if (below.size() < 64 || above.size() < 64) return;
    const double lo = medianOf(below), hi = medianOf(above);
    if (!(hi > lo)) return;
    std::vector<double> t0(static_cast<std::size_t>(nx)), t1(t0.size()), tz(t0.size());
    // At most some 64 rows a plane: a distance field puts most of a plane between the levels.
    const Index rowStep = std::max(kProfileLineStep, ny / 64);
    for (Index y = 0; y + 1 < ny; y += rowStep) {
        rowOfT(plane + y * nx, nx, lo, hi, t0);
        rowOfT(plane + (y + 1) * nx, nx, lo, hi, t1);
        rowOfT(next + y * nx, nx, lo, hi, tz);
        for (std::size_t x = 0; x + 1 < t0.size(); ++x) {
            const double sx = (t0[x + 1] - t0[x]) / h[0], sy = (t1[x] - t0[x]) / h[1], sz = (tz[x] - t0[x]) / h[2];
            const double s2 = sx * sx + sy * sy + sz * sz;
            if (!(s2 > 0.0)) continue;  // NaN: a sample out of the levels' range
            out.nz2.push_back(static_cast<float>(sz * sz / s2));
            out.sigma2.push_back(static_cast<float>(1.0 / s2));
        }
    }
}

/// Fits sigma_n^2 = (1 - n_z^2) sigma_xy^2 + n_z^2 sigma_z^2 through the medians of five
/// bins of n_z^2 (bins of at least 64 samples, weighted by their counts), where the bins
/// used span at least 0.4 of n_z^2 and both sigmas come out positive.
void fitAxisBlur(BlurSamples& b, SampledPlanes& s) {
    std::array<std::vector<float>, 5> nz2, sigma2;
    for (std::size_t i = 0; i < b.nz2.size(); ++i) {
        const std::size_t k = std::min<std::size_t>(4, static_cast<std::size_t>(b.nz2[i] * 5.0f));
        nz2[k].push_back(b.nz2[i]);
        sigma2[k].push_back(b.sigma2[i]);
    }
    double w = 0, wx = 0, wy = 0, wxx = 0, wxy = 0, xlo = 1, xhi = 0;
    for (std::size_t k = 0; k < 5; ++k) {
        if (nz2[k].size() < 64) continue;
        const double n = static_cast<double>(nz2[k].size()), x = medianOf(nz2[k]), y = medianOf(sigma2[k]);
        w += n, wx += n * x, wy += n * y, wxx += n * x * x, wxy += n * x * y;
        xlo = std::min(xlo, x), xhi = std::max(xhi, x);
    }
    if (!(xhi - xlo >= 0.4)) return;
    const double slope = (w * wxy - wx * wy) / (w * wxx - wx * wx);
    const double xy = (wy - slope * wx) / w, z = xy + slope;
    if (!(xy > 0.0 && z > 0.0)) return;
    s.blurSigmaXY = std::sqrt(xy);
    s.blurSigmaZ = std::sqrt(z);
    s.blurPoints = static_cast<Index>(b.nz2.size());
}

/// Fill the profile fields of `s` from the planes' profiles.
void summarise(PlaneProfiles& p, SampledPlanes& s) {
    s.profilePoints = static_cast<Index>(p.ratios.size());
    if (!p.ratios.empty()) s.profileCurvature = medianOf(p.ratios);
    if (!p.steps.empty()) s.isosurfaceStep = medianOf(p.steps);
    if (!p.flat.empty()) s.noiseSigma = 1.4826 * medianOf(p.flat) / std::sqrt(6.0);
}

}  // namespace

SampledPlanes samplePlanes(const std::function<std::unique_ptr<io::VolumeReader>()>& open,
                         bool parallel, std::optional<double> isovalue, std::uint64_t& bytesRead,
                         bool axisBlur) {
    std::unique_ptr<io::VolumeReader> first = open();
    const io::VolumeInfo info = first->info();
    const Index3 n = info.geometry.dims;
    if (info.geometry.vertexCount() <= 0) throw ValueError("samplePlanes: the volume is empty");
    axisBlur = axisBlur && isovalue.has_value();
    // With the axis blur each plane is read with the next one (the last plane alone).
    std::vector<Box> boxes;
    for (const Index z : rangeSamplePlanes(n.z))
        boxes.push_back({{0, 0, z}, {n.x, n.y, axisBlur ? std::min(z + 2, n.z) : z + 1}});
    const auto planeSize = static_cast<std::size_t>(n.x * n.y);
    bytesRead = 0;
    return visitScalarType(info.type, [&](auto tag) {
        using T = decltype(tag);
        std::mutex guard;
        SampleRange total;
        PlaneProfiles all;
        BlurSamples blur;
        readBoxesOnThreads<T>(
            std::move(first), open, boxes, parallel,
            [&](const T* p, std::size_t count) {
                const SampleRange r = sampleMinMax(p, planeSize);
                PlaneProfiles mine;
                BlurSamples myBlur;
                if (isovalue) profiles(p, n.x, n.y, *isovalue, mine);
                if (axisBlur && count == 2 * planeSize)
                    blurSamples(p, p + planeSize, n.x, n.y, info.geometry.spacingMm, *isovalue, myBlur);
                const std::lock_guard<std::mutex> lock(guard);
                total.lo = std::min(total.lo, r.lo);
                total.hi = std::max(total.hi, r.hi);
                all.append(mine);
                blur.append(myBlur);
            },
            bytesRead);
        SampledPlanes s;
        s.minValue = total.lo;
        s.maxValue = total.hi;
        summarise(all, s);
        fitAxisBlur(blur, s);
        return s;
    });
}

SampledPlanes samplePlanes(const Volume& volume, std::optional<double> isovalue, bool axisBlur) {
    if (volume.components() != 1) throw ValueError("samplePlanes: needs a scalar volume");
    if (volume.geometry().vertexCount() <= 0) throw ValueError("samplePlanes: the volume is empty");
    const Index3 n = volume.dims();
    return visitScalarType(volume.scalarType(), [&](auto tag) {
        using T = decltype(tag);
        SampleRange total;
        PlaneProfiles all;
        BlurSamples blur;
        const auto planeSize = static_cast<std::size_t>(n.x * n.y);
        for (const Index z : rangeSamplePlanes(n.z)) {
            const T* plane = volume.data<T>() + static_cast<std::size_t>(z) * planeSize;
            const SampleRange r = sampleRange(plane, planeSize);
            if (r.nonFinite)
                throw ValueError("samplePlanes: volume '" + volume.sourcePath +
                                 "' holds NaN or infinite samples");
            total.lo = std::min(total.lo, r.lo);
            total.hi = std::max(total.hi, r.hi);
            if (!isovalue) continue;
            profiles(plane, n.x, n.y, *isovalue, all);
            if (axisBlur && z + 1 < n.z)
                blurSamples(plane, plane + planeSize, n.x, n.y, volume.geometry().spacingMm, *isovalue, blur);
        }
        SampledPlanes s;
        s.minValue = total.lo;
        s.maxValue = total.hi;
        summarise(all, s);
        fitAxisBlur(blur, s);
        return s;
    });
}

std::pair<double, double> sampledValueRange(
    const std::function<std::unique_ptr<io::VolumeReader>()>& open, bool parallel,
    std::uint64_t& bytesRead) {
    const SampledPlanes s = samplePlanes(open, parallel, std::nullopt, bytesRead);
    return {s.minValue, s.maxValue};
}

std::pair<double, double> sampledValueRange(const Volume& volume) {
    const SampledPlanes s = samplePlanes(volume, std::nullopt);
    return {s.minValue, s.maxValue};
}

VolumeStats computeStats(io::VolumeReader& reader, Index slabPlanes, int bins, bool withHistogram) {
    const io::VolumeInfo& info = reader.info();
    const Index3 n = info.geometry.dims;
    slabPlanes = checkedSlabPlanes(info, slabPlanes, bins);
    return visitScalarType(info.type, [&](auto tag) {
        using T = decltype(tag);
        detail::PageBuffer<T> buffer(static_cast<std::size_t>(n.x * n.y * slabPlanes), T{});
        auto slabs = [&](auto&& f) {
            for (Index z = 0; z < n.z; z += slabPlanes) {
                const Box box{{0, 0, z}, {n.x, n.y, std::min(z + slabPlanes, n.z)}};
                reader.readBox(box, buffer.data());
                f(buffer.data(), static_cast<std::size_t>(box.count()));
            }
        };
        return statsKernel<T>(slabs, static_cast<std::size_t>(bins), info.sourcePath, withHistogram);
    });
}

}  // namespace sharpct
