// Tests of eval.hpp, reproducing the paper's Tables 2, 3, 4 and 6 "in spirit" on the synthetic
// fields of Table 1 (synth.hpp), and exact checks on the authors' small test volumes.
//
// The paper's fields are described, not given, so ours differ in sizes and constants; the
// tolerances below say how far each number may sit from the paper's and why.
#include "sharpct/eval.hpp"

#include "sharpct/io/nrrd.hpp"
#include "sharpct/synth.hpp"
#include "sharpct/vertex.hpp"

#include "support/shared_data.hpp"
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <map>

using namespace sharpct;

namespace {

const std::filesystem::path kData = SHARPCT_TESTDATA_DIR;

const MethodMetrics& method(const EvalReport& r, const std::string& name) {
    for (const MethodMetrics& m : r.methods)
        if (m.name == name) return m;
    throw std::runtime_error("no method " + name);
}

/// RELIGRAD's metrics alone (the sweeps need no other column).
MethodMetrics religradMetrics(const SynthSpec& spec, double alpha2Deg) {
    const SynthField f = synthesize(spec);
    ReliableParams p;
    p.alpha2Deg = alpha2Deg;
    const GridGeometry& geom = f.scalar.geometry();
    const GradientField g = computeGradients(f.scalar, geom.vertexBox(), f.isovalue, 1e-3);
    return evaluateMarks("religrad", g, religrad(g, geom, p).reliable, f.gradient,
                         activeCubeVertices(g, geom), true);
}

EvalReport evaluateSynth(const SynthSpec& spec, double alpha2Deg = 20.0) {
    const SynthField f = synthesize(spec);
    ReliableParams p;
    p.alpha2Deg = alpha2Deg;
    return evaluateAll(f.scalar, f.gradient, f.isovalue, 1e-3, p);
}

struct PaperRow {
    const char* name;
    double cdiff, algo1, algo2, findReliable, religrad;  // Table 2, degrees
    Index dist1, dist2, distReligrad;                    // Table 3
};

// Table 2 and Table 3 of the paper, alpha2 = 20 degrees.
const PaperRow kPaper[] = {
    {"cube", 48.3, 0.7, 0.0, 0.0, 0.0, 3, 4, 3},
    {"annulus", 44.03, 2.79, 0.02, 0.02, 0.02, 3, 4, 2},
    {"flange", 45.4, 2.1, 0.04, 0.04, 9.8, 4, 6, 4},
    {"twocube", 61.86, 6.1, 0.0, 0.0, 19.8, 4, 5, 3},
    {"cannon", 29.7, 12.3, 0.5, 0.5, 0.5, 2, 4, 2},
    {"cone", 57.5, 1.6, 1.11, 1.11, 13.1, 3, 4, 2},
};

}  // namespace

TEST(PaperTables, Table2And3OnTheTable1Fields) {
    for (const PaperRow& row : kPaper) {
        const EvalReport r = evaluateSynth(defaultSynthSpec(row.name));
        const MethodMetrics &cd = method(r, "central_difference"), &a1 = method(r, "algorithm1"),
                            &a2 = method(r, "algorithm2"), &fr = method(r, "findreliable"),
                            &rg = method(r, "religrad");
        std::printf("%-8s CDiff %6.2f (%5.2f)  Alg1 %5.2f (%5.2f)  Alg2 %5.2f (%4.2f)  "
                    "FindRel %5.2f (%4.2f)  ReliGrad %5.2f (%4.2f)  dist %ld/%ld/%ld (%ld/%ld/%ld)\n",
                    row.name, cd.maxAngleDeg, row.cdiff, a1.maxAngleDeg, row.algo1, a2.maxAngleDeg,
                    row.algo2, fr.maxAngleDeg, row.findReliable, rg.maxAngleDeg, row.religrad,
                    long(a1.maxL1Distance), long(a2.maxL1Distance), long(rg.maxL1Distance),
                    long(row.dist1), long(row.dist2), long(row.distReligrad));
        // Central differences err by tens of degrees at the discontinuities (paper: 30-62).
        EXPECT_GT(cd.maxAngleDeg, 25.0) << row.name;
        // Algorithm 2 and FINDRELIABLE mark (almost) only correct gradients; the paper's
        // worst is 1.11 degrees. Allowed: 2 degrees above the paper (our cone tip and flange
        // radii differ), never more than 3.
        EXPECT_LT(a2.maxAngleDeg, std::min(row.algo2 + 2.0, 3.0)) << row.name;
        EXPECT_LT(fr.maxAngleDeg, std::min(row.findReliable + 2.0, 3.0)) << row.name;
        // Algorithm 2 is never worse than Algorithm 1 (the paper's point of phi2).
        EXPECT_LE(a2.maxAngleDeg, a1.maxAngleDeg + 1e-9) << row.name;
        // RELIGRAD extends with predictions accepted within alpha2, so its worst angle may
        // grow up to alpha2 (the paper: up to 19.8 at alpha2 = 20), never beyond.
        EXPECT_LT(rg.maxAngleDeg, 20.0) << row.name;
        EXPECT_GE(rg.maxAngleDeg, fr.maxAngleDeg - 1e-9) << row.name;
        // Table 3 distances: within one of the paper's, and the extension never lengthens them.
        EXPECT_LE(std::abs(a1.maxL1Distance - row.dist1), 1) << row.name;
        EXPECT_LE(std::abs(a2.maxL1Distance - row.dist2), 1) << row.name;
        EXPECT_LE(std::abs(rg.maxL1Distance - row.distReligrad), 1) << row.name;
        EXPECT_LE(rg.maxL1Distance, fr.maxL1Distance) << row.name;
    }
}

TEST(PaperTables, Table4UniformNoise) {
    struct Row {
        const char* name;
        double noise, alpha2, maxAngle;
        Index dist;
    };
    const Row rows[] = {{"cube", 0.1, 20, 7.5, 5},    {"annulus", 0.1, 20, 8.1, 3},
                        {"cone", 0.1, 20, 12.7, 3},   {"cube", 0.2, 30, 12.8, 7},
                        {"annulus", 0.2, 30, 14.1, 5}, {"cone", 0.2, 30, 19, 6}};
    for (const Row& row : rows) {
        SynthSpec spec = defaultSynthSpec(row.name);
        spec.noise = row.noise;
        spec.seed = 5;
        const EvalReport r = evaluateSynth(spec, row.alpha2);
        const MethodMetrics& rg = method(r, "religrad");
        std::printf("%-8s noise %.1f alpha2 %2.0f: max angle %5.2f (paper %5.2f), dist %ld (%ld)\n",
                    row.name, row.noise, row.alpha2, rg.maxAngleDeg, row.maxAngle,
                    long(rg.maxL1Distance), long(row.dist));
        // One noise realisation (the paper's is unknown): the worst angle may exceed the
        // paper's by up to 4 degrees and the distance by one; both stay below alpha2 + 1.
        EXPECT_LT(rg.maxAngleDeg, row.maxAngle + 4.0) << row.name << " " << row.noise;
        EXPECT_LT(rg.maxAngleDeg, row.alpha2 + 1.0) << row.name << " " << row.noise;
        EXPECT_LE(rg.maxL1Distance, row.dist + 1) << row.name << " " << row.noise;
        // Noise spoils central differences far more than RELIGRAD.
        EXPECT_GT(method(r, "central_difference").maxAngleDeg, rg.maxAngleDeg + 20.0);
    }
}

TEST(PaperTables, Table6Alpha2Sweep) {
    // Flange and TwoCube, alpha2 = 5..30. The paper: the worst angle grows with alpha2 and
    // stays near alpha2 (Flange 4.1, 9.8, 14.2, 19.7, 21.9, 25.0), Dist2Grad 3-5; on TwoCube
    // alpha2 = 30 lets a few wrong gradients in (73.1 degrees, "only 2 vertices above 30").
    const double flangePaper[] = {4.11, 9.8, 14.2, 19.7, 21.9, 25.0};
    double previous[2] = {0, 0};
    for (int k = 0; k < 6; ++k) {
        const double alpha2 = 5.0 * (k + 1);
        int f = 0;
        for (const char* name : {"flange", "twocube"}) {
            const MethodMetrics rg = religradMetrics(defaultSynthSpec(name), alpha2);
            std::printf("%-8s alpha2 %2.0f: max angle %6.2f p99 %5.2f dist %ld\n", name, alpha2,
                        rg.maxAngleDeg, rg.p99AngleDeg, long(rg.maxL1Distance));
            EXPECT_GE(rg.maxAngleDeg, previous[f] - 1e-9) << name << " " << alpha2;
            previous[f] = rg.maxAngleDeg;
            EXPECT_GE(rg.maxL1Distance, 3) << name;
            EXPECT_LE(rg.maxL1Distance, 5) << name;
            if (f == 0) {
                // Our flange follows the paper's row within 3 degrees.
                EXPECT_NEAR(rg.maxAngleDeg, flangePaper[k], 3.0) << alpha2;
            }
            if (alpha2 <= 20.0) {
                EXPECT_LT(rg.maxAngleDeg, alpha2) << name;
            }
            // Even where the worst case breaks down, 99% of reliable gradients stay within alpha2.
            EXPECT_LT(rg.p99AngleDeg, alpha2) << name;
            ++f;
        }
    }
}

TEST(SharedData, CentralDifferencesAreExactInsideLinearPieces) {
    SHARPCT_REQUIRE_SHARED_DATA();
    // The authors' fields are L-inf / Euclidean distances: piecewise linear (cube, edge,
    // corner files). Where the 7-point stencil lies in one piece (the exact gradient is the
    // same, non-zero, at all 7 points), eq. 1 is exact: angle 0 up to float rounding.
    int files = 0;
    for (const auto& entry : std::filesystem::directory_iterator(kData)) {
        const std::string name = entry.path().filename().string();
        if (name.find(".grad.") != std::string::npos || name.find("noise") != std::string::npos ||
            name.find("cylinder") != std::string::npos || entry.path().extension() != ".nrrd")
            continue;
        const Volume s = io::readNrrd(entry.path());
        std::filesystem::path gradPath = entry.path();
        gradPath.replace_extension(".grad.nrrd");
        const Volume exact = io::readNrrd(gradPath);
        const GradientField g = computeGradients(s, s.geometry().vertexBox(), 1.0, 1e-6);
        int checked = 0;
        forEach(s.geometry().vertexBox().expanded(-1), [&](const Index3& p) {
            const Vec3d e{exact.valueAt(p, 0), exact.valueAt(p, 1), exact.valueAt(p, 2)};
            if (dot(e, e) == 0.0) return;
            for (int d = 0; d < 3; ++d)
                for (int step : {-1, 1}) {
                    Index3 q = p;
                    q[d] += step;
                    for (int c = 0; c < 3; ++c)
                        if (exact.valueAt(q, c) != e[c]) return;
                }
            ++checked;
            EXPECT_LT(angleDeg(toVec3d(g.normal(p)), e), 1e-3) << name;
        });
        // 4^3 files have only 8 interior vertices, all next to a crease; 10^3 ones have many.
        if (s.dims().x >= 10) EXPECT_GT(checked, 10) << name;
        ++files;
    }
    EXPECT_GE(files, 15);
}

TEST(SharedData, SolverRecoversTheCubeCornerFromExactGradients) {
    SHARPCT_REQUIRE_SHARED_DATA();
    // corner.K.A10: L-inf distance to a point c near grid corner K; the level set sigma has a
    // corner at c +- sigma per axis. Planes from the exact gradients around it (Section 5)
    // must meet there to 1e-6.
    for (const char* file : {"corner.0.A10", "corner.1.A10", "corner.3.A10", "corner.4.A10",
                             "corner.7.A10"}) {
        const Volume s = io::readNrrd(kData / (std::string(file) + ".nrrd"));
        const Volume exact = io::readNrrd(kData / (std::string(file) + ".grad.nrrd"));
        const double sigma = 4.5;
        std::istringstream centreText(s.keyValues.at("center"));
        Vec3d c{}, corner{};
        for (int d = 0; d < 3; ++d) {
            centreText >> c[d];
            corner[d] = c[d] < 5.0 ? c[d] + sigma : c[d] - sigma;
        }
        std::vector<PlaneSample> planes;
        forEach(s.geometry().vertexBox(), [&](const Index3& p) {
            const Vec3d e{exact.valueAt(p, 0), exact.valueAt(p, 1), exact.valueAt(p, 2)};
            const Vec3d x{double(p.x), double(p.y), double(p.z)};
            if (dot(e, e) == 0.0 || std::fabs(x[0] - corner[0]) > 2 ||
                std::fabs(x[1] - corner[1]) > 2 || std::fabs(x[2] - corner[2]) > 2)
                return;
            planes.push_back({x, e, s.valueAt(p)});
        });
        const VertexSolve r = solveVertex(planes.data(), planes.size(), sigma, {5, 5, 5}, 0.1);
        EXPECT_EQ(r.largeValues, 3) << file;
        for (int d = 0; d < 3; ++d) EXPECT_NEAR(r.x[d], corner[d], 1e-5) << file;  // float data
    }
}

TEST(SharedData, NoisyCubeHasNoSpacingAndSpoilsCentralDifferences) {
    SHARPCT_REQUIRE_SHARED_DATA();
    std::vector<std::string> warnings;
    io::NrrdReadOptions opt;
    opt.warn = [&](const std::string& w) { warnings.push_back(w); };
    const Volume noisy = io::readNrrd(kData / "cube3D.A10x.unoiseB.nrrd", opt);
    EXPECT_EQ(noisy.geometry().spacingMm, (Vec3d{1, 1, 1}));
    EXPECT_FALSE(warnings.empty());
    const Volume clean = io::readNrrd(kData / "cube3D.A10x.nrrd");
    const Volume exact = io::readNrrd(kData / "cube3D.A10x.grad.nrrd");
    ReliableParams p;
    const EvalReport a = evaluateAll(clean, exact, 3.1, 1e-6, p);
    const EvalReport b = evaluateAll(noisy, exact, 3.1, 1e-6, p);
    EXPECT_GT(method(b, "central_difference").p50AngleDeg, method(a, "central_difference").p50AngleDeg);
    // A 10^3 grid leaves no room for the 3-step sequences around a radius-3 cube: nothing is
    // reliable, and the metrics say so instead of inventing numbers.
    EXPECT_EQ(method(a, "religrad").marked, 0);
    EXPECT_EQ(method(a, "religrad").maxL1Distance, -1);
}
