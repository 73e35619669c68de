// io::resampleZ: the reader that puts a scan with coarse slices on planes as fine as its
// pixels. Checked on fields whose interpolation is known exactly (Keys' cubic convolution
// reproduces quadratics), on every box decomposition, and end to end: a CT phantom with
// z 1.5x coarser meets the accuracy targets through runJob only with the resampling.
#include "sharpct/io/resample_z.hpp"

#include "sharpct/io/memory_reader.hpp"
#include "sharpct/io/nrrd.hpp"
#include "sharpct/io/ply.hpp"
#include "sharpct/job.hpp"
#include "sharpct/phantom.hpp"
#include "sharpct/score.hpp"

#include "support/temp_dir.hpp"
#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <cstring>
#include <vector>

using namespace sharpct;

namespace {

/// A uint16 volume of dims (6, 5, nz), spacing (0.1, 0.1, hz), holding f(x, y, z) rounded.
template <class F>
Volume makeVolume(Index nz, double hz, F&& f) {
    GridGeometry g;
    g.dims = {6, 5, nz};
    g.spacingMm = {0.1, 0.1, hz};
    g.originMm = {1.0, -2.0, 3.0};
    Volume v(g, ScalarType::UInt16);
    std::uint16_t* d = v.data<std::uint16_t>();
    for (Index z = 0; z < nz; ++z)
        for (Index y = 0; y < 5; ++y)
            for (Index x = 0; x < 6; ++x) *d++ = static_cast<std::uint16_t>(f(x, y, z));
    v.sourcePath = "test";
    return v;
}

std::vector<float> readAll(io::VolumeReader& r) {
    std::vector<float> out(static_cast<std::size_t>(r.info().geometry.vertexCount()));
    r.readBox(r.info().geometry.vertexBox(), out.data());
    return out;
}

}  // namespace

TEST(ResampleZ, FactorIsTheRatioOfZToTheFinerOfXAndY) {
    GridGeometry g;
    g.spacingMm = {0.1, 0.2, 0.25};
    EXPECT_DOUBLE_EQ(io::isotropicZFactor(g), 2.5);
    g.spacingMm = {0.2, 0.2, 0.2};
    EXPECT_EQ(io::isotropicZFactor(g), 1.0);
    g.spacingMm = {0.2, 0.2, 0.205};  // within 5 %: left alone
    EXPECT_EQ(io::isotropicZFactor(g), 1.0);
    g.spacingMm = {0.4, 0.4, 0.2};  // z finer: left alone
    EXPECT_EQ(io::isotropicZFactor(g), 1.0);
}

TEST(ResampleZ, GeometryIsDenserAlongZOnly) {
    const Volume v = makeVolume(9, 0.25, [](Index, Index, Index z) { return 100 * z; });
    const auto r = io::resampleZ(std::make_unique<io::MemoryReader>(v), 2.5);
    const GridGeometry& g = r->info().geometry;
    EXPECT_EQ(g.dims.x, 6);
    EXPECT_EQ(g.dims.y, 5);
    EXPECT_EQ(g.dims.z, 21);  // planes 0 .. 20 at source 0 .. 8
    EXPECT_DOUBLE_EQ(g.spacingMm[2], 0.1);
    EXPECT_DOUBLE_EQ(g.spacingMm[0], 0.1);
    EXPECT_EQ(g.originMm, v.geometry().originMm);
    EXPECT_EQ(r->info().type, ScalarType::Float32);
    EXPECT_THROW(io::resampleZ(std::make_unique<io::MemoryReader>(v), 1.0), ValueError);
}

TEST(ResampleZ, QuadraticsAreInterpolatedExactlyAndSourcePlanesCopied) {
    // f = 3 + 2x + y + 5 z + 7 z^2 (in source planes): Keys' kernel reproduces it wherever
    // all four taps are inside the volume.
    auto f = [](double x, double y, double z) { return 3.0 + 2.0 * x + y + 5.0 * z + 7.0 * z * z; };
    const Volume v = makeVolume(10, 0.3, [&](Index x, Index y, Index z) { return f(x, y, z); });
    const double factor = 3.0;
    const auto r = io::resampleZ(std::make_unique<io::MemoryReader>(v), factor);
    const std::vector<float> all = readAll(*r);
    const Index nz = r->info().geometry.dims.z;
    ASSERT_EQ(nz, 28);
    for (Index z = 0; z < nz; ++z) {
        const double s = z / factor;
        const bool inside = s >= 1.0 && s <= 8.0;
        for (Index y = 0; y < 5; ++y)
            for (Index x = 0; x < 6; ++x) {
                const float got = all[static_cast<std::size_t>((z * 5 + y) * 6 + x)];
                if (z % 3 == 0) EXPECT_EQ(got, static_cast<float>(f(x, y, s))) << z;  // a copy
                else if (inside) EXPECT_NEAR(got, f(x, y, s), 2e-3 * f(x, y, s)) << z;
            }
    }
}

TEST(ResampleZ, EveryBoxDecompositionReadsTheSameBits) {
    const Volume v = makeVolume(13, 0.25, [](Index x, Index y, Index z) {
        return 1000.0 + 300.0 * std::sin(0.7 * x + 0.3 * y + 1.1 * z) + 17.0 * z;
    });
    const auto whole = io::resampleZ(std::make_unique<io::MemoryReader>(v), 2.5);
    const std::vector<float> all = readAll(*whole);
    const GridGeometry& g = whole->info().geometry;
    const auto parts = io::resampleZ(std::make_unique<io::MemoryReader>(v), 2.5);
    for (Index z = 0; z < g.dims.z; ++z)          // plane by plane, in z order,
        for (Index y = 0; y < g.dims.y; y += 2) {  // in tiles of rows and half rows
            for (Index x0 : {Index{0}, Index{3}}) {
                const Box b{{x0, y, z}, {x0 + 3, std::min<Index>(y + 2, g.dims.y), z + 1}};
                std::vector<float> part(static_cast<std::size_t>(b.count()));
                parts->readBox(b, part.data());
                std::size_t k = 0;
                for (Index yy = b.lo.y; yy < b.hi.y; ++yy)
                    for (Index xx = b.lo.x; xx < b.hi.x; ++xx, ++k)
                        ASSERT_EQ(std::memcmp(&part[k], &all[static_cast<std::size_t>((z * g.dims.y + yy) * g.dims.x + xx)], 4), 0)
                            << xx << " " << yy << " " << z;
            }
        }
    EXPECT_GT(parts->bytesRead(), 0u);
}

TEST(ResampleZSharpen, LinearFieldsStayAndStepsSteepen) {
    // s + a (s - G s): G reproduces a linear field away from the edges, so the mask leaves it
    // as it is; a blurred step gets steeper at its middle (and overshoots beside it).
    const io::ZSharpen sharpen{0.8, 0.6};
    const Volume ramp = makeVolume(16, 0.3, [](Index x, Index, Index z) { return 1000.0 + 40.0 * z + x; });
    const auto plain = io::resampleZ(std::make_unique<io::MemoryReader>(ramp), 3.0);
    const auto sharp = io::resampleZ(std::make_unique<io::MemoryReader>(ramp), 3.0, sharpen);
    const std::vector<float> a = readAll(*plain), b = readAll(*sharp);
    const Index nz = plain->info().geometry.dims.z;
    for (Index z = 4 * 3; z < nz - 4 * 3; ++z)  // 3 slices (the mask's radius) and a tap from the edges
        for (std::size_t i = 0; i < 30; ++i)
            EXPECT_NEAR(b[static_cast<std::size_t>(z) * 30 + i], a[static_cast<std::size_t>(z) * 30 + i], 2e-3) << z;

    const Volume step = makeVolume(16, 0.3, [](Index, Index, Index z) {
        return 10000.0 + 30000.0 / (1.0 + std::exp(-(static_cast<double>(z) - 7.5) / 0.8));
    });
    const auto soft = io::resampleZ(std::make_unique<io::MemoryReader>(step), 3.0);
    const auto steep = io::resampleZ(std::make_unique<io::MemoryReader>(step), 3.0, sharpen);
    const std::vector<float> c = readAll(*soft), d = readAll(*steep);
    const auto slope = [](const std::vector<float>& v, Index z) { return v[static_cast<std::size_t>(z + 1) * 30] - v[static_cast<std::size_t>(z - 1) * 30]; };
    const Index middle = static_cast<Index>(7.5 * 3.0);
    EXPECT_GT(slope(d, middle), 1.05 * slope(c, middle));  // (1 + a) - a * 1.45 / 1.66: 1.075 expected
    EXPECT_LT(d[0], c[0] + 1.0f);  // the edge slices repeated: no ringing from outside
}

TEST(ResampleZSharpen, EveryBoxDecompositionReadsTheSameBits) {
    const Volume v = makeVolume(13, 0.25, [](Index x, Index y, Index z) {
        return 1000.0 + 300.0 * std::sin(0.7 * x + 0.3 * y + 1.1 * z) + 17.0 * z;
    });
    const io::ZSharpen sharpen{0.8, 0.6};
    const auto whole = io::resampleZ(std::make_unique<io::MemoryReader>(v), 2.5, sharpen);
    const std::vector<float> all = readAll(*whole);
    const GridGeometry& g = whole->info().geometry;
    const auto parts = io::resampleZ(std::make_unique<io::MemoryReader>(v), 2.5, sharpen);
    for (Index z0 = 0; z0 < g.dims.z; z0 += 3) {  // slabs of 3 planes, in halves of the rows
        for (Index x0 : {Index{0}, Index{3}}) {
            const Box b{{x0, 0, z0}, {x0 + 3, g.dims.y, std::min<Index>(z0 + 3, g.dims.z)}};
            std::vector<float> part(static_cast<std::size_t>(b.count()));
            parts->readBox(b, part.data());
            std::size_t k = 0;
            forEach(b, [&](const Index3& p) {
                ASSERT_EQ(std::memcmp(&part[k++], &all[static_cast<std::size_t>(g.linearVertex(p))], 4), 0)
                    << p.x << " " << p.y << " " << p.z;
            });
        }
    }
    const auto unsharp = io::resampleZ(std::make_unique<io::MemoryReader>(v), 2.5);
    EXPECT_NE(readAll(*unsharp), all);  // it does change the samples
}

class ResampleZJob : public sharpct_test::TempDirTest {
protected:
    ResampleZJob() : TempDirTest("sharpct-resample") {}
};

TEST_F(ResampleZJob, CtPhantomWithCoarseSlicesIsFoundResampledAndNotOnItsOwnGrid) {
    // bench/ct_suite.py's block-r123-z25: tilted, z 2.5x coarser, PSF 0.8 voxel, noise 1.5 %.
    // On the scan's own grid one z step turns the holes' walls past the curvature bound and
    // their bands of unreliable normals read as edges; resampled (and sharpened along z),
    // precision and recall rise (measured 0.954 / 0.953 against 0.939 / 0.877).
    PhantomSpec spec;
    spec.part = "block";
    spec.rotationAxis = {1, 2, 3};
    spec.rotationDeg = 37.0;
    spec.dims = {160, 160, 64};
    spec.spacingMm = {0.1, 0.1, 0.25};
    spec.psfSigmaVoxels = {0.8, 0.8, 0.8};
    spec.noise = 0.015;
    const std::string input = file("block.nrrd");
    io::writeNrrd(input, makePhantom(spec));
    const PhantomTruth truth = phantomTruth(spec);
    auto run = [&](bool resample, const char* out) {
        JobOptions o;
        o.input = input;
        o.outputDir = mDir / out;
        o.params.resampleZ = resample;
        const JobReport report = runJob(o);
        EXPECT_NEAR(report.summary["grid"]["resample_z_factor"].get<double>(), resample ? 2.5 : 1.0, 1e-12);
        EXPECT_EQ(report.summary["dims"][2].get<Index>(), 64);
        return scoreFeatures(truth, io::readPly(mDir / out / "features.ply"));
    };
    const FeatureScore on = run(true, "on"), off = run(false, "off");
    std::printf("z 2.5x, resampled: edge P %.3f R %.3f corner R %.3f; not: edge P %.3f R %.3f corner R %.3f\n",
                on.edgePrecision, on.edgeRecall, on.cornerRecall, off.edgePrecision, off.edgeRecall,
                off.cornerRecall);
    EXPECT_GE(on.edgePrecision, 0.92);
    EXPECT_GE(on.edgeRecall, 0.92);
    EXPECT_GE(on.cornerRecall, 0.90);
    EXPECT_EQ(on.filletFeatures, 0);
    // The grid's own z: false edges along the holes, tilted creases missed (measured with the
    // smoothing of a grid as read, 0.6 voxel: P 0.939, R 0.877).
    EXPECT_GT(on.edgePrecision, off.edgePrecision);
    EXPECT_GE(on.edgeRecall - off.edgeRecall, 0.05);
}
