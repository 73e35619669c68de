// Tests for stats.hpp: range, histogram binning, and the ISO-50 rule on synthetic volumes with
// known plateaus. Tolerances: the ISO-50 rule reports histogram modes at bin centres, and the
// mode of a few 10^4 noisy samples wanders by up to about two bins (measured over 300 seeds
// for each case below: at most 1.8 bins), so peaks and iso50 are checked to two bin widths.
#include "sharpct/stats.hpp"

#include "sharpct/error.hpp"
#include "sharpct/io/memory_reader.hpp"
#include "sharpct/policy.hpp"

#include <gtest/gtest.h>

#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <limits>
#include <numeric>
#include <random>
#include <string>
#include <type_traits>
#include <vector>

using namespace sharpct;

namespace {

// Run f, expect E whose message holds `part`.
template <class E, class F>
void expectThrowWith(F&& f, const std::string& part) {
    try {
        f();
    } catch (const E& e) {
        EXPECT_NE(std::string(e.what()).find(part), std::string::npos) << e.what();
        return;
    } catch (const std::exception& e) {
        ADD_FAILURE() << "wrong exception type; message: " << e.what();
        return;
    }
    ADD_FAILURE() << "no exception thrown";
}

GridGeometry cubeGeometry(Index n) {
    GridGeometry g;
    g.dims = {n, n, n};
    return g;
}

// Two plateaus with Gaussian noise: "material" (value hi) inside a centred box holding about
// `materialFraction` of the voxels, "background" (value lo) elsewhere. Values are clamped to
// T's range and rounded for integer T.
template <class T>
Volume twoPlateaus(Index n, double lo, double sigmaLo, double hi, double sigmaHi,
                   double materialFraction, unsigned seed = 1) {
    Volume v(cubeGeometry(n), scalarTypeOf<T>());
    std::mt19937 rng(seed);
    std::normal_distribution<double> noiseLo(0.0, sigmaLo), noiseHi(0.0, sigmaHi);
    const double side = std::cbrt(materialFraction) * static_cast<double>(n);
    const double a = 0.5 * (static_cast<double>(n) - side), b = a + side;
    T* p = v.data<T>();
    forEach(v.geometry().vertexBox(), [&](const Index3& q) {
        const bool inside = q.x >= a && q.x < b && q.y >= a && q.y < b && q.z >= a && q.z < b;
        double x = inside ? hi + noiseHi(rng) : lo + noiseLo(rng);
        if constexpr (std::is_integral_v<T>) {
            x = std::round(x);
            x = std::clamp(x, static_cast<double>(std::numeric_limits<T>::lowest()),
                           static_cast<double>(std::numeric_limits<T>::max()));
        }
        p[v.geometry().linearVertex(q)] = static_cast<T>(x);
    });
    return v;
}

void expectBimodal(const VolumeStats& st, double lo, double hi, double tolBins) {
    ASSERT_TRUE(st.bimodal);
    ASSERT_EQ(st.peaks.size(), 2u);
    const double tol = tolBins * st.binWidth;
    EXPECT_NEAR(st.peaks[0], lo, tol);
    EXPECT_NEAR(st.peaks[1], hi, tol);
    EXPECT_NEAR(st.iso50, 0.5 * (lo + hi), tol);
    EXPECT_DOUBLE_EQ(st.iso50, 0.5 * (st.peaks[0] + st.peaks[1]));
}

std::uint64_t total(const VolumeStats& st) {
    return std::accumulate(st.histogram.begin(), st.histogram.end(), std::uint64_t{0});
}

TEST(Stats, BimodalFloatFindsBothPlateaus) {
    // Half the voxels material: peaks within one bin width of the plateau values.
    const Volume v = twoPlateaus<float>(40, 100.0, 5.0, 1000.0, 20.0, 0.5);
    const VolumeStats st = computeStats(v);
    EXPECT_EQ(st.histogram.size(), 256u);
    EXPECT_EQ(total(st), 40u * 40u * 40u);
    EXPECT_EQ(st.sampleCount, 40u * 40u * 40u);
    EXPECT_DOUBLE_EQ(st.binLow, st.minValue);
    EXPECT_NEAR(st.binWidth, (st.maxValue - st.minValue) / 256.0, 1e-12);
    expectBimodal(st, 100.0, 1000.0, 2.0);
}

TEST(Stats, BimodalWithLittleMaterial) {
    // A small part in a large field of view: about 5% material, as in a typical CT scan.
    const Volume v = twoPlateaus<double>(48, -1000.0, 10.0, 2000.0, 30.0, 0.05, 7);
    const VolumeStats st = computeStats(v);
    expectBimodal(st, -1000.0, 2000.0, 2.0);
}

TEST(Stats, BimodalIntegerTypes) {
    {
        const Volume v = twoPlateaus<std::uint16_t>(40, 1000.0, 30.0, 30000.0, 300.0, 0.3, 3);
        const VolumeStats st = computeStats(v);
        EXPECT_EQ(st.binWidth, std::ceil((st.maxValue - st.minValue + 1.0) / 256.0));
        EXPECT_EQ(st.binLow, st.minValue - 0.5);
        EXPECT_EQ(total(st), 40u * 40u * 40u);
        expectBimodal(st, 1000.0, 30000.0, 2.0);
    }
    {
        const Volume v = twoPlateaus<std::uint8_t>(32, 20.0, 3.0, 200.0, 5.0, 0.4, 5);
        const VolumeStats st = computeStats(v);
        EXPECT_EQ(st.binWidth, 1.0);
        expectBimodal(st, 20.0, 200.0, 2.0);
    }
    {
        const Volume v = twoPlateaus<std::int16_t>(32, -500.0, 20.0, 1500.0, 40.0, 0.2, 9);
        expectBimodal(computeStats(v), -500.0, 1500.0, 2.0);
    }
}

TEST(Stats, UnimodalFallsBackToMidRange) {
    const Volume v = twoPlateaus<float>(32, 500.0, 50.0, 500.0, 50.0, 0.5, 11);
    const VolumeStats st = computeStats(v);
    EXPECT_FALSE(st.bimodal);
    ASSERT_EQ(st.peaks.size(), 1u);
    // A single broad peak (sigma 50): its mode is noisier than its bin width; half a sigma.
    EXPECT_NEAR(st.peaks[0], 500.0, 25.0);
    EXPECT_DOUBLE_EQ(st.iso50, 0.5 * (st.minValue + st.maxValue));

    // A flat (uniform) histogram has no peaks to speak of: its noise must not make one.
    Volume u(cubeGeometry(32), ScalarType::Float32);
    std::mt19937 rng(13);
    std::uniform_real_distribution<float> uni(0.0f, 1.0f);
    float* p = u.data<float>();
    for (std::size_t i = 0; i < u.byteCount() / sizeof(float); ++i) p[i] = uni(rng);
    const VolumeStats su = computeStats(u);
    EXPECT_FALSE(su.bimodal);
    EXPECT_DOUBLE_EQ(su.iso50, 0.5 * (su.minValue + su.maxValue));
}

TEST(Stats, StrayVoxelsAreNotASecondPeak) {
    // Ten voxels of metal far above a unimodal background: no second peak (too few samples),
    // while 3% of the voxels at that value are one.
    Volume v = twoPlateaus<float>(32, 500.0, 20.0, 500.0, 20.0, 0.5, 17);
    float* p = v.data<float>();
    for (std::size_t i = 0; i < 10; ++i) p[i * 997] = 5000.0f;
    EXPECT_FALSE(computeStats(v).bimodal);
    const std::size_t n = v.byteCount() / sizeof(float);
    for (std::size_t i = 0; i < n * 3 / 100; ++i) p[i * 31 % n] = 5000.0f;
    const VolumeStats st = computeStats(v);
    ASSERT_TRUE(st.bimodal);
    EXPECT_NEAR(st.peaks[1], 5000.0, st.binWidth);
}

TEST(Stats, ConstantVolume) {
    Volume f(cubeGeometry(4), ScalarType::Float32);
    for (std::size_t i = 0; i < 64; ++i) f.data<float>()[i] = 2.5f;
    const VolumeStats st = computeStats(f);
    EXPECT_EQ(st.minValue, 2.5);
    EXPECT_EQ(st.maxValue, 2.5);
    ASSERT_EQ(st.histogram.size(), 1u);
    EXPECT_EQ(st.histogram[0], 64u);
    EXPECT_EQ(st.binWidth, 0.0);
    EXPECT_FALSE(st.bimodal);
    EXPECT_EQ(st.iso50, 2.5);
    ASSERT_EQ(st.peaks.size(), 1u);
    EXPECT_EQ(st.peaks[0], 2.5);

    Volume i(cubeGeometry(4), ScalarType::Int32);
    for (std::size_t k = 0; k < 64; ++k) i.data<std::int32_t>()[k] = -7;
    const VolumeStats si = computeStats(i);
    ASSERT_EQ(si.histogram.size(), 1u);
    EXPECT_EQ(si.binWidth, 1.0);
    EXPECT_EQ(si.peaks[0], -7.0);
    EXPECT_EQ(si.iso50, -7.0);
}

TEST(Stats, RangeMeanAndBinning) {
    // uint8 over its full range: one value per bin, values at the bin centres.
    GridGeometry g;
    g.dims = {256, 1, 1};
    Volume v(g, ScalarType::UInt8);
    for (int k = 0; k < 256; ++k) v.data<std::uint8_t>()[k] = static_cast<std::uint8_t>(k);
    VolumeStats st = computeStats(v);
    EXPECT_EQ(st.minValue, 0.0);
    EXPECT_EQ(st.maxValue, 255.0);
    EXPECT_DOUBLE_EQ(st.meanValue, 127.5);
    ASSERT_EQ(st.histogram.size(), 256u);
    for (std::size_t b = 0; b < 256; ++b) {
        EXPECT_EQ(st.histogram[b], 1u);
        EXPECT_EQ(st.binCentre(b), static_cast<double>(b));
    }
    // Fewer bins: whole values per bin (3 here), so every bin but the last holds 3.
    st = computeStats(v, 100);
    EXPECT_EQ(st.binWidth, 3.0);
    ASSERT_EQ(st.histogram.size(), 86u);
    for (std::size_t b = 0; b + 1 < st.histogram.size(); ++b) EXPECT_EQ(st.histogram[b], 3u);
    EXPECT_EQ(st.histogram.back(), 1u);
    EXPECT_EQ(st.binCentre(0), 1.0);

    // Float: the maximum lands in the last bin.
    Volume f(g, ScalarType::Float64);
    for (int k = 0; k < 256; ++k) f.data<double>()[k] = -1.0 + 0.01 * k;
    st = computeStats(f, 16);
    ASSERT_EQ(st.histogram.size(), 16u);
    EXPECT_EQ(total(st), 256u);
    EXPECT_EQ(st.histogram[15], 16u);
    EXPECT_NEAR(st.meanValue, -1.0 + 0.01 * 127.5, 1e-12);
}

// The slab-by-slab statistics of a reader (one counting pass for 8/16-bit samples, two passes
// otherwise) equal the in-memory ones, and the range-only pass gives the same range.
template <class T>
void expectReaderStatsEqual(const Volume& v) {
    const VolumeStats ref = computeStats(v);
    io::MemoryReader reader(v);
    const VolumeStats st = computeStats(reader, 7);
    EXPECT_EQ(st.minValue, ref.minValue);
    EXPECT_EQ(st.maxValue, ref.maxValue);
    EXPECT_EQ(st.sampleCount, ref.sampleCount);
    EXPECT_NEAR(st.meanValue, ref.meanValue, 1e-9 * std::max(1.0, std::fabs(ref.meanValue)));
    EXPECT_EQ(st.histogram, ref.histogram);
    EXPECT_EQ(st.binWidth, ref.binWidth);
    EXPECT_EQ(st.iso50, ref.iso50);
    EXPECT_EQ(st.bimodal, ref.bimodal);
    const VolumeStats range = computeRange(reader, 5);
    EXPECT_EQ(range.minValue, ref.minValue);
    EXPECT_EQ(range.maxValue, ref.maxValue);
    EXPECT_EQ(range.sampleCount, ref.sampleCount);
    // The range alone has a mean where counting the values gave it for free.
    constexpr bool kCounted = std::is_integral_v<T> && sizeof(T) <= 2;
    if (kCounted)
        EXPECT_NEAR(range.meanValue, ref.meanValue, 1e-9 * std::max(1.0, std::fabs(ref.meanValue)));
    else
        EXPECT_TRUE(std::isnan(range.meanValue));
    // Slabs read on every thread, a reader each: the same statistics.
    for (const bool withHistogram : {true, false}) {
        std::uint64_t bytes = 0;
        const VolumeStats par = computeStatsParallel(
            [&] { return std::make_unique<io::MemoryReader>(v); }, 3, 256, withHistogram, bytes);
        EXPECT_EQ(par.minValue, ref.minValue);
        EXPECT_EQ(par.maxValue, ref.maxValue);
        EXPECT_EQ(par.sampleCount, ref.sampleCount);
        if (withHistogram || kCounted)
            EXPECT_NEAR(par.meanValue, ref.meanValue,
                        1e-9 * std::max(1.0, std::fabs(ref.meanValue)));
        else
            EXPECT_TRUE(std::isnan(par.meanValue));
        if (withHistogram || sizeof(T) <= 2) {
            EXPECT_EQ(par.histogram, ref.histogram);
            EXPECT_EQ(par.iso50, ref.iso50);
        }
        // Read once (8/16-bit samples: one counting pass; or the range only), else twice.
        const std::uint64_t passes = withHistogram && !(std::is_integral_v<T> && sizeof(T) <= 2) ? 2 : 1;
        EXPECT_EQ(bytes, passes * static_cast<std::uint64_t>(v.byteCount()));
    }
}

TEST(Stats, ReaderPassesEqualTheInMemoryStatistics) {
    expectReaderStatsEqual<float>(twoPlateaus<float>(40, 0.1, 0.02, 0.9, 0.03, 0.3));
    expectReaderStatsEqual<std::uint16_t>(twoPlateaus<std::uint16_t>(40, 9000, 300, 41000, 500, 0.2));
    expectReaderStatsEqual<std::int8_t>(twoPlateaus<std::int8_t>(40, -90, 5, 60, 4, 0.4));
    expectReaderStatsEqual<std::uint8_t>(twoPlateaus<std::uint8_t>(40, 30, 5, 200, 4, 0.4));
    expectReaderStatsEqual<std::int32_t>(twoPlateaus<std::int32_t>(40, -5000, 50, 7000, 60, 0.3));
}

TEST(Stats, ParallelPassReportsTheFirstBadSlabWhateverTheScheduling) {
    // Two NaN samples in different slabs of a raw float file: a sequential pass names the
    // first; so must the parallel one, every time.
    const GridGeometry g = cubeGeometry(32);
    std::vector<float> data(static_cast<std::size_t>(g.vertexCount()), 1.0f);
    const auto at = [&](Index x, Index y, Index z) { return static_cast<std::size_t>(x + 32 * (y + 32 * z)); };
    data[at(3, 4, 5)] = std::numeric_limits<float>::quiet_NaN();
    data[at(7, 8, 29)] = std::numeric_limits<float>::quiet_NaN();
    const std::filesystem::path file =
        std::filesystem::temp_directory_path() / ("sharpct-stats-" + std::to_string(::getpid()) + ".raw");
    {
        std::ofstream out(file, std::ios::binary);
        out.write(reinterpret_cast<const char*>(data.data()), static_cast<std::streamsize>(data.size() * sizeof(float)));
    }
    io::RawOptions raw;
    raw.dims = g.dims;
    raw.type = ScalarType::Float32;
    for (int run = 0; run < 5; ++run) {
        std::uint64_t bytes = 0;
        try {
            (void)computeStatsParallel([&] { return io::openVolume(file.string(), raw); }, 1, 256,
                                       false, bytes);
            ADD_FAILURE() << "no error";
        } catch (const FormatError& e) {
            EXPECT_NE(std::string(e.what()).find("voxel (3,4,5)"), std::string::npos) << e.what();
        }
    }
    std::filesystem::remove(file);
}

TEST(Stats, RejectsBadInput) {
    expectThrowWith<ValueError>([] { (void)computeStats(Volume()); }, "empty");
    expectThrowWith<ValueError>(
        [] { (void)computeStats(Volume(cubeGeometry(2), ScalarType::Float32, 3)); },
        "found 3 components");
    expectThrowWith<ValueError>(
        [] { (void)computeStats(Volume(cubeGeometry(2), ScalarType::Float32), 1); },
        "bins must be at least 2");
    Volume v(cubeGeometry(2), ScalarType::Float32);
    v.sourcePath = "scan.nrrd";
    v.data<float>()[5] = std::numeric_limits<float>::quiet_NaN();
    expectThrowWith<ValueError>([&] { (void)computeStats(v); }, "scan.nrrd");
    v.data<float>()[5] = std::numeric_limits<float>::infinity();
    expectThrowWith<ValueError>([&] { (void)computeStats(v); }, "NaN or infinite");
}

}  // namespace

namespace {

// sampleMinMax against a plain scan: every length up to a few vectors of every type, the
// smallest and the largest value at every position (vector lanes, the vector tail, the
// scalar tail).
template <class T>
void expectMinMaxFoundAnywhere() {
    std::mt19937 rng(7);
    std::uniform_int_distribution<int> mid(10, 100);
    for (std::size_t n = 1; n <= 3 * 32 + 5; ++n) {
        std::vector<T> v(n);
        for (T& x : v) x = static_cast<T>(mid(rng));
        for (std::size_t at = 0; at < n; ++at) {
            std::vector<T> w = v;
            w[at] = static_cast<T>(3);
            w[n - 1 - at] = static_cast<T>(120);
            const SampleRange r = sampleMinMax(w.data(), n);
            const auto [lo, hi] = std::minmax_element(w.begin(), w.end());
            ASSERT_EQ(r.lo, static_cast<double>(*lo)) << n << " " << at;
            ASSERT_EQ(r.hi, static_cast<double>(*hi)) << n << " " << at;
        }
    }
}

}  // namespace

TEST(Stats, MinMaxKernelFindsTheExtremesAtEveryPosition) {
    expectMinMaxFoundAnywhere<float>();
    expectMinMaxFoundAnywhere<double>();
    expectMinMaxFoundAnywhere<std::uint8_t>();
    expectMinMaxFoundAnywhere<std::int8_t>();
    expectMinMaxFoundAnywhere<std::uint16_t>();
    expectMinMaxFoundAnywhere<std::int16_t>();
    expectMinMaxFoundAnywhere<std::uint32_t>();
    expectMinMaxFoundAnywhere<std::int32_t>();
}

TEST(Stats, TheMinimumGradientsRangeComesFromAFixedSampleOfPlanes) {
    // Up to 32 planes, all of them; beyond, 32 evenly spaced ones, plane (2i + 1) nz / 64.
    for (Index nz = 1; nz <= 32; ++nz) {
        std::vector<Index> all(static_cast<std::size_t>(nz));
        std::iota(all.begin(), all.end(), Index(0));
        EXPECT_EQ(rangeSamplePlanes(nz), all);
    }
    const std::vector<Index> planes = rangeSamplePlanes(196);
    ASSERT_EQ(planes.size(), 32u);
    EXPECT_EQ(planes.front(), 3);   // 196 / 64
    EXPECT_EQ(planes.back(), 192);  // 63 * 196 / 64
    for (std::size_t i = 1; i < planes.size(); ++i) {
        EXPECT_GE(planes[i] - planes[i - 1], 6);
        EXPECT_LE(planes[i] - planes[i - 1], 7);
    }

    // 70 planes: the range of the sampled ones, not of the volume; an extreme in a skipped
    // plane is not seen. Through readers (one thread or several) and in memory alike.
    const GridGeometry g{{9, 5, 70}, {1.0, 1.0, 1.0}, {0.0, 0.0, 0.0}};
    Volume v(g, ScalarType::Float32);
    forEach(g.vertexBox(), [&](const Index3& p) { v.setValueAt(p, 0.01 * double(p.x + 9 * p.y)); });
    const std::vector<Index> sampled = rangeSamplePlanes(70);
    ASSERT_EQ(sampled[0], 1);
    v.setValueAt({4, 2, 0}, -50.0);  // plane 0: skipped
    v.setValueAt({3, 1, 1}, -7.0);   // plane 1: sampled
    v.setValueAt({8, 4, 69}, 90.0);  // plane 69: skipped (the last sampled is 68)
    v.setValueAt({0, 3, sampled[20]}, 11.0);
    ASSERT_EQ(std::find(sampled.begin(), sampled.end(), 69), sampled.end());
    const std::pair<double, double> expected(-7.0, 11.0);
    EXPECT_EQ(sampledValueRange(v), expected);
    for (const bool parallel : {false, true}) {
        std::uint64_t bytes = 0;
        EXPECT_EQ(sampledValueRange([&] { return std::make_unique<io::MemoryReader>(v); }, parallel,
                                    bytes),
                  expected);
        EXPECT_EQ(bytes, 32u * 9 * 5 * sizeof(float));
    }
}

TEST(Stats, SamplePlanesMeasureTheProfileAcrossTheIsosurfaceAndTheNoise) {
    // Along x: a linear ramp (a distance field) has no profile curvature and no noise; a step
    // blurred by sigma 1 has a curvature of about 1 one voxel off its crossing; white noise
    // of sigma 0.05 is measured as such on the plateaus.
    const GridGeometry g{{64, 24, 40}, {1.0, 1.0, 1.0}, {0.0, 0.0, 0.0}};
    Volume ramp(g, ScalarType::Float32), step(g, ScalarType::Float32), noisy(g, ScalarType::Float32);
    std::mt19937 rng(5);
    std::normal_distribution<double> noise(0.0, 0.05);
    forEach(g.vertexBox(), [&](const Index3& p) {
        const double d = double(p.x) - 31.7 + 0.1 * p.y;
        ramp.setValueAt(p, d);
        step.setValueAt(p, 0.5 * std::erfc(-d / std::sqrt(2.0)));
        noisy.setValueAt(p, 0.5 * std::erfc(-d / std::sqrt(2.0)) + noise(rng));
    });
    const SampledPlanes r = samplePlanes(ramp, 0.0);
    EXPECT_GT(r.profilePoints, 100);
    EXPECT_LT(r.profileCurvature, 1e-4);
    EXPECT_LT(r.noiseSigma, 1e-5);
    EXPECT_NEAR(r.isosurfaceStep, 1.0, 1e-4);
    const SampledPlanes s = samplePlanes(step, 0.5);
    EXPECT_GT(s.profileCurvature, 0.5);
    EXPECT_LT(s.noiseSigma, 1e-5);
    const SampledPlanes n = samplePlanes(noisy, 0.5);
    EXPECT_NEAR(n.noiseSigma, 0.05, 0.005);
    // The reader passes measure the same.
    for (const bool parallel : {false, true}) {
        std::uint64_t bytes = 0;
        const SampledPlanes m = samplePlanes([&] { return std::make_unique<io::MemoryReader>(noisy); }, parallel, 0.5, bytes);
        EXPECT_EQ(m.profilePoints, n.profilePoints);
        EXPECT_DOUBLE_EQ(m.profileCurvature, n.profileCurvature);
        EXPECT_DOUBLE_EQ(m.noiseSigma, n.noiseSigma);
    }
    // Without an isovalue only the range.
    EXPECT_EQ(samplePlanes(noisy, std::nullopt).profilePoints, 0);
}

TEST(Stats, SamplePlanesMeasureTheBlurAcrossPixelsAndAcrossSlices) {
    // Slices 2.5 times the pixels; two planar steps through the middle, one steep (n_z^2 0.09)
    // for x < 3.2 mm, one flat (n_z^2 0.8) beyond, each blurred as a PSF of 0.09 mm across
    // the pixels and 0.21 mm across the slices blurs it: sigma_n^2 = (1 - n_z^2) 0.09^2 +
    // n_z^2 0.21^2 mm^2.
    const GridGeometry g{{64, 64, 26}, {0.1, 0.1, 0.25}, {0.0, 0.0, 0.0}};
    constexpr double sxy = 0.09, sz = 0.21;
    const std::array<Vec3d, 2> normals{{{0.9, 0.3, 0.3}, {0.3, 0.4, 1.0}}};
    Volume clean(g, ScalarType::Float32), noisy(g, ScalarType::Float32);
    std::mt19937 rng(3);
    std::normal_distribution<double> noise(0.0, 0.015);
    forEach(g.vertexBox(), [&](const Index3& p) {
        const Vec3d& m = normals[p.x < 32 ? 0 : 1];
        const double length = std::sqrt(m[0] * m[0] + m[1] * m[1] + m[2] * m[2]), nz = m[2] / length;
        const double d = (m[0] * (0.1 * p.x - 3.2) + m[1] * (0.1 * p.y - 3.2) + m[2] * (0.25 * p.z - 3.1)) / length;
        const double sigma = std::sqrt((1.0 - nz * nz) * sxy * sxy + nz * nz * sz * sz);
        const double f = 0.5 * std::erfc(-d / (sigma * std::sqrt(2.0)));
        clean.setValueAt(p, f);
        noisy.setValueAt(p, f + noise(rng));
    });
    const SampledPlanes s = samplePlanes(clean, 0.5, true);
    EXPECT_GT(s.blurPoints, 1000);
    EXPECT_NEAR(s.blurSigmaXY, sxy, 0.05 * sxy);
    EXPECT_NEAR(s.blurSigmaZ, sz, 0.05 * sz);
    const SampledPlanes n = samplePlanes(noisy, 0.5, true);
    EXPECT_NEAR(n.blurSigmaXY, sxy, 0.15 * sxy);
    EXPECT_NEAR(n.blurSigmaZ, sz, 0.15 * sz);
    // Without the flag nothing is measured; the reader passes measure the same.
    EXPECT_EQ(samplePlanes(clean, 0.5).blurPoints, 0);
    for (const bool parallel : {false, true}) {
        std::uint64_t bytes = 0;
        const SampledPlanes m =
            samplePlanes([&] { return std::make_unique<io::MemoryReader>(noisy); }, parallel, 0.5, bytes, true);
        EXPECT_EQ(m.blurPoints, n.blurPoints);
        EXPECT_DOUBLE_EQ(m.blurSigmaXY, n.blurSigmaXY);
        EXPECT_DOUBLE_EQ(m.blurSigmaZ, n.blurSigmaZ);
    }
    // The sharpening that undoes the slices' extra blur, b^2 = 0.21^2 - 0.09^2 mm^2: (b / (h_z
    // sigma))^2 with a mask of sigma 0.8 slice; none for slices no blurrier; the fixed amount
    // where nothing was measured.
    SampledPlanes exact;
    exact.blurPoints = 1000;
    exact.blurSigmaXY = sxy;
    exact.blurSigmaZ = sz;
    EXPECT_NEAR(chooseSharpenZAmount(exact, g, 0.8), (sz * sz - sxy * sxy) / (0.25 * 0.25 * 0.64), 1e-12);
    exact.blurSigmaZ = 0.08;
    EXPECT_EQ(chooseSharpenZAmount(exact, g, 0.8), 0.0);
    EXPECT_EQ(chooseSharpenZAmount(SampledPlanes{}, g, 0.8), kSharpenZUnmeasured);
}
