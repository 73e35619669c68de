// The run policy in one place (detail/run_plan.hpp): the plan's choices from a volume, the
// passes it makes and skips, the in-core volume as the streaming readers read it, the checks
// and the phases it tells the interrupter. `sharpct run` and findFeatures both plan with it
// (their agreement byte for byte: sharpct_test.cpp).
#include "sharpct/detail/run_plan.hpp"

#include "sharpct/error.hpp"
#include "sharpct/gradient.hpp"
#include "sharpct/io/memory_reader.hpp"
#include "sharpct/phantom.hpp"
#include "sharpct/policy.hpp"

#include "support/expect_throw.hpp"

#include <gtest/gtest.h>

#include <cstring>
#include <string>
#include <vector>

using namespace sharpct;

namespace {

/// A blurred box with slices 1.5 times as thick as the pixels: every default is chosen.
Volume boxScan() {
    PhantomSpec spec;
    spec.part = "box";
    spec.dims = {48, 44, 36};
    spec.spacingMm = {0.1, 0.1, 0.15};
    spec.rotationAxis = {1.0, 2.0, 3.0};
    spec.rotationDeg = 25.0;
    return makePhantom(spec);
}

detail::VolumeOpener opener(const Volume& v) {
    return [&v] { return std::make_unique<io::MemoryReader>(v); };
}

struct Recorder final : Interrupter {
    std::vector<std::string> phases;
    int asked = 0;
    void start(const char* phase) override { phases.emplace_back(phase); }
    bool wasInterrupted(double) override {
        ++asked;
        return false;
    }
};

TEST(RunPlan, ChoosesIsoFiftySmoothingResamplingAndTheMinimumGradientFromTheVolume) {
    const Volume scan = boxScan();
    detail::RunRequest rq;
    rq.threads = 2;
    const detail::RunPlan plan = detail::prepareRun(opener(scan), rq);
    EXPECT_TRUE(plan.statsPass);
    EXPECT_EQ(plan.isovalue.source, "iso50");
    EXPECT_EQ(plan.isovalue.value, plan.stats.iso50);
    ASSERT_TRUE(plan.sample.has_value());
    EXPECT_EQ(plan.resampleZFactor, chooseResampleZ(scan.geometry(), *plan.sample));
    EXPECT_NEAR(plan.resampleZFactor, 1.5, 1e-12);
    EXPECT_EQ(plan.info.geometry.dims.x, 48);
    EXPECT_GT(plan.info.geometry.dims.z, 36);  // the planes the run works on
    EXPECT_EQ(plan.input.geometry.dims.z, 36);
    EXPECT_EQ(plan.params.isovalue, plan.isovalue.value);
    // Resampled: the resampled grid's smoothing, not that of a grid as read.
    EXPECT_EQ(plan.params.smoothSigmaVoxels, chooseSmoothing(*plan.sample, plan.resampleZFactor));
    EXPECT_EQ(plan.params.smoothSigmaVoxels,
              (Vec3d{kSmoothingResampledVoxels, kSmoothingResampledVoxels, kSmoothingResampledVoxels}));
    // The minimum gradient is in value/mm of the grid worked on (the resampled one).
    EXPECT_EQ(plan.params.minGradient,
              defaultMinGradient(plan.sample->minValue, plan.sample->maxValue, plan.info.geometry));
    EXPECT_EQ(plan.params.threads, 2);
    EXPECT_GT(plan.bytesRead, scan.byteCount());  // every sample (16-bit: one pass), and the sample planes
    const std::unique_ptr<io::VolumeReader> r = plan.openMainPass();
    EXPECT_EQ(r->info().geometry.dims, plan.info.geometry.dims);
}

TEST(RunPlan, AGivenIsovalueAndDefaultsSkipEveryPassAndTheMainPassChecksTheRange) {
    const Volume scan = boxScan();
    detail::RunRequest rq;
    rq.name = "scan";
    rq.isovalue = 25000.0;
    rq.minGradient = 100.0;
    rq.smoothSigmaVoxels = Vec3d{0.5, 0.5, 0.5};
    rq.params.resampleZ = false;
    Recorder rec;
    rq.interrupter = &rec;
    const detail::RunPlan plan = detail::prepareRun(opener(scan), rq);
    EXPECT_FALSE(plan.statsPass);
    EXPECT_FALSE(plan.sample.has_value());
    EXPECT_EQ(plan.bytesRead, 0u);  // the header only
    EXPECT_TRUE(rec.phases.empty());
    EXPECT_EQ(plan.isovalue.source, "option");
    EXPECT_EQ(plan.params.minGradient, 100.0);
    EXPECT_EQ(plan.params.smoothSigmaVoxels, (Vec3d{0.5, 0.5, 0.5}));
    EXPECT_EQ(plan.resampleZFactor, 1.0);
    EXPECT_EQ(plan.info.geometry.dims, scan.dims());
    plan.checkIsovalueInRange({10000.0, 40000.0});
    EXPECT_THROW_WITH(plan.checkIsovalueInRange({30000.0, 40000.0}), ValueError,
                      "scan: isovalue 25000 (from option) is outside the data range (30000, 40000]");
}

TEST(RunPlan, TellsThePhaseAndAsksAfterTheStatisticsAndTheSamplePlanes) {
    const Volume scan = boxScan();
    detail::RunRequest rq;
    Recorder rec;
    rq.interrupter = &rec;
    detail::prepareRun(opener(scan), rq);
    EXPECT_EQ(rec.phases, std::vector<std::string>{"statistics pass"});
    EXPECT_EQ(rec.asked, 2);
    rq.inCore = true;
    rec = Recorder();
    detail::prepareRun(opener(scan), rq);
    EXPECT_EQ(rec.phases, std::vector<std::string>{"reading"});
}

TEST(RunPlan, InCoreHoldsTheResampledVolumeTheReadersRead) {
    const Volume scan = boxScan();
    detail::RunRequest rq;
    rq.inCore = true;
    const detail::RunPlan plan = detail::prepareRun(opener(scan), rq);
    ASSERT_GT(plan.resampleZFactor, 1.0);
    EXPECT_EQ(plan.volume.dims(), plan.info.geometry.dims);
    const Volume streamed = io::readWholeVolume(*plan.open());
    ASSERT_EQ(streamed.byteCount(), plan.volume.byteCount());
    EXPECT_EQ(std::memcmp(streamed.bytes(), plan.volume.bytes(), streamed.byteCount()), 0);
    // The same choices as the streaming plan.
    rq.inCore = false;
    const detail::RunPlan streaming = detail::prepareRun(opener(scan), rq);
    EXPECT_EQ(streaming.isovalue.value, plan.isovalue.value);
    EXPECT_EQ(streaming.params.minGradient, plan.params.minGradient);
    EXPECT_EQ(streaming.resampleZFactor, plan.resampleZFactor);
}

TEST(RunPlan, RejectsATooSmallGridAndBadParameters) {
    const Volume flat(GridGeometry{{8, 8, 1}, {1.0, 1.0, 1.0}, {0.0, 0.0, 0.0}}, ScalarType::Float32);
    detail::RunRequest rq;
    rq.name = "flat";
    EXPECT_THROW_WITH(detail::prepareRun(opener(flat), rq), FormatError, "flat: needs at least 2 samples per axis");
    const Volume scan = boxScan();
    rq.params.reliable.alpha1Deg = 95.0;
    EXPECT_THROW_WITH(detail::prepareRun(opener(scan), rq), ValueError, "--alpha1 must be in (0, 90)");
}

}  // namespace
