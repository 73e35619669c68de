// World coordinates through every header: units, flipped and rotated direction matrices and
// origins of NRRD, MetaImage, HDF5 and TIFF inputs put the features of `run` where the
// analytic corners of the synthetic cube lie in that world; `convert` keeps the geometry; bad
// geometry is one error line naming the file, exit 2, no outputs.
#include "sharpct/io/gradients_h5.hpp"
#include "sharpct/io/nrrd.hpp"
#include "sharpct/io/ply.hpp"
#include "sharpct/synth.hpp"

#include "support/slurp.hpp"
#include "support/temp_dir.hpp"

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include <sys/wait.h>
#include <tiffio.h>

#include <array>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <string>
#include <vector>

namespace fs = std::filesystem;
using namespace sharpct;

namespace {

struct Result {
    int exitCode;
    std::string err;
};

using sharpct_test::slurp;

/// How many times `word` occurs in `text`.
std::size_t occurrences(const std::string& text, const std::string& word) {
    std::size_t n = 0;
    for (std::size_t at = text.find(word); at != std::string::npos; at = text.find(word, at + 1)) ++n;
    return n;
}

std::string replaced(std::string s, const std::string& from, const std::string& to) {
    const std::size_t at = s.find(from);
    EXPECT_NE(at, std::string::npos) << from;
    if (at != std::string::npos) s.replace(at, from.size(), to);
    return s;
}

std::string num(double v) {
    char b[40];
    std::snprintf(b, sizeof b, "%.17g", v);
    return b;
}

using Mat = std::array<Vec3d, 3>;  // columns: the world vectors of grid x, y, z

Vec3d apply(const Mat& d, const Vec3d& v) {
    Vec3d w{};
    for (int r = 0; r < 3; ++r) w[r] = d[0][r] * v[0] + d[1][r] * v[1] + d[2][r] * v[2];
    return w;
}

// Rz(30 deg) Rx(50 deg): a rotation with no zero entries.
Mat rotation() {
    const double a = 30.0 * M_PI / 180.0, b = 50.0 * M_PI / 180.0;
    const double ca = std::cos(a), sa = std::sin(a), cb = std::cos(b), sb = std::sin(b);
    // Columns of Rz * Rx.
    return {{{ca, sa, 0.0}, {-sa * cb, ca * cb, sb}, {sa * sb, -ca * sb, cb}}};
}

class WorldGeometry : public sharpct_test::TempDirTest {
protected:
    WorldGeometry() : TempDirTest("sharpct-world") {}

    void SetUp() override {
        TempDirTest::SetUp();
        mSpec = defaultSynthSpec("cube");
        mSpec.dims = {40, 40, 40};
        io::writeNrrd(mDir / "plain.nrrd", synthesize(mSpec).scalar);
    }

    Result run(const std::string& args, const std::string& stdoutPath = "/dev/null") {
        const fs::path err = mDir / "stderr.txt";
        const std::string cmd =
            std::string(SHARPCT_CLI) + " " + args + " >" + stdoutPath + " 2>" + err.string();
        const int status = std::system(cmd.c_str());
        Result r{WIFEXITED(status) ? WEXITSTATUS(status) : -1, slurp(err)};
        fs::remove(err);
        return r;
    }

    // The plain cube's header with its 1 mm axis-aligned geometry replaced by 500 um voxels
    // along `dirs` and an origin, both written in micrometres.
    fs::path micrometreCopy(const std::string& name, const Mat& dirs, const Vec3d& originMm) {
        std::string text = slurp(mDir / "plain.nrrd");
        std::string d;
        for (const Vec3d& u : dirs)
            d += " (" + num(500 * u[0]) + "," + num(500 * u[1]) + "," + num(500 * u[2]) + ")";
        text = replaced(text,
                        "space directions: (1,0,0) (0,1,0) (0,0,1)\n"
                        "space units: \"mm\" \"mm\" \"mm\"\n",
                        "space directions:" + d + "\nspace units: \"um\" \"um\" \"um\"\n");
        text = replaced(text, "space origin: (0,0,0)",
                        "space origin: (" + num(1000 * originMm[0]) + "," +
                            num(1000 * originMm[1]) + "," + num(1000 * originMm[2]) + ")");
        const fs::path p = mDir / name;
        std::ofstream(p, std::ios::binary) << text;
        return p;
    }

    std::vector<IsoVertex> features(const fs::path& input, const std::string& out,
                                    const std::string& extra = "") {
        const Result r =
            run("run " + input.string() + " -q -o " + (mDir / out).string() + " " + extra);
        EXPECT_EQ(r.exitCode, 0) << r.err;
        return io::readPly(mDir / out / "features.ply");
    }

    // Every feature of `got` is the plain run's (same cube) moved into the world of
    // origin + D (0.5 * p), its edge direction turned by D; and the corners lie within a
    // quarter voxel of the cube's analytic corners in that world.
    void expectWorld(const std::vector<IsoVertex>& got, const Mat& dirs, const Vec3d& originMm) {
        const std::vector<IsoVertex> plain = io::readPly(mDir / "plain-out" / "features.ply");
        ASSERT_EQ(got.size(), plain.size());
        for (std::size_t i = 0; i < got.size(); ++i) {
            SCOPED_TRACE(i);
            ASSERT_EQ(got[i].cube, plain[i].cube);
            ASSERT_EQ(got[i].type, plain[i].type);
            const Vec3d p = plain[i].positionMm;
            const Vec3d w = apply(dirs, {0.5 * p[0], 0.5 * p[1], 0.5 * p[2]});
            const Vec3d e = apply(dirs, {plain[i].direction[0], plain[i].direction[1],
                                         plain[i].direction[2]});
            for (int k = 0; k < 3; ++k) {
                EXPECT_NEAR(got[i].positionMm[k], originMm[k] + w[k], 1e-4);
                EXPECT_NEAR(got[i].direction[k], e[k], 1e-5);
            }
        }
        const SharpFeatures truth = sharpFeatures(mSpec);  // 1 mm grid, origin 0
        ASSERT_EQ(truth.cornersMm.size(), 8u);
        for (const Vec3d& c : truth.cornersMm) {
            const Vec3d w = apply(dirs, {0.5 * c[0], 0.5 * c[1], 0.5 * c[2]});
            double best = 1e9;
            for (const IsoVertex& v : got)
                if (v.type == VertexType::Corner)
                    best = std::min(best, std::hypot(v.positionMm[0] - originMm[0] - w[0],
                                                     v.positionMm[1] - originMm[1] - w[1],
                                                     v.positionMm[2] - originMm[2] - w[2]));
            EXPECT_LT(best, 0.25 * 0.5) << c[0] << " " << c[1] << " " << c[2];
        }
    }

    SynthSpec mSpec;
};

const Mat kIdentity = {{{1, 0, 0}, {0, 1, 0}, {0, 0, 1}}};
const Mat kFlip = {{{-1, 0, 0}, {0, 1, 0}, {0, 0, -1}}};  // x and z reversed (LPS <-> RAS)
const Mat kSwapFlip = {{{0, 1, 0}, {-1, 0, 0}, {0, 0, -1}}};  // det -1: a flip and a turn

}  // namespace

TEST_F(WorldGeometry, MicrometresFlipsRotationsAndOriginsPutFeaturesInTheWorld) {
    features(mDir / "plain.nrrd", "plain-out");
    const Vec3d origin{12.5, -40.25, 7.0};
    for (const auto& [name, dirs] :
         std::vector<std::pair<std::string, Mat>>{{"scaled", kIdentity},
                                                  {"flip", kFlip},
                                                  {"swapflip", kSwapFlip},
                                                  {"rotated", rotation()}}) {
        SCOPED_TRACE(name);
        const fs::path in = micrometreCopy(name + ".nrrd", dirs, origin);
        const std::vector<IsoVertex> got = features(in, name + "-out");
        expectWorld(got, dirs, origin);
        const auto summary = nlohmann::json::parse(slurp(mDir / (name + "-out") / "summary.json"));
        EXPECT_EQ(summary["units"], "mm");
        for (int d = 0; d < 3; ++d) {
            EXPECT_NEAR(summary["spacing"][d].get<double>(), 0.5, 1e-12);
            EXPECT_NEAR(summary["origin"][d].get<double>(), origin[d], 1e-12);
            for (int k = 0; k < 3; ++k)
                EXPECT_NEAR(summary["directions"][d][k].get<double>(), dirs[d][k], 1e-12);
        }
    }
}

TEST_F(WorldGeometry, ConvertKeepsTheWorldThroughEveryFormat) {
    features(mDir / "plain.nrrd", "plain-out");
    const Vec3d origin{-3.0, 5.5, 100.0};
    const fs::path in = micrometreCopy("rotated.nrrd", rotation(), origin);
    const std::vector<IsoVertex> ref = features(in, "ref");
    // MetaImage (TransformMatrix), HDF5 (directions attribute), TIFF (the description) and
    // NRRD again: each read back gives the same features as the original, bit for bit.
    for (const char* out : {"r.mha", "r.mhd", "r.h5", "r.tif", "r-slices", "r.nrrd"}) {
        SCOPED_TRACE(out);
        const std::string format = std::string(out) == "r-slices" ? " --format tiff" : "";
        const Result c = run("convert " + in.string() + " " + (mDir / out).string() + format);
        ASSERT_EQ(c.exitCode, 0) << c.err;
        EXPECT_EQ(c.err.find("warning"), std::string::npos) << c.err;
        const std::vector<IsoVertex> got = features(mDir / out, std::string(out) + "-out");
        ASSERT_EQ(got.size(), ref.size());
        // NRRD holds spacing times direction, whose length may round by an ulp; the others
        // hold spacing and directions apart, exactly.
        const bool exact = std::string(out) != "r.nrrd";
        for (std::size_t i = 0; i < got.size(); ++i)
            for (int k = 0; k < 3; ++k) {
                if (exact) {
                    EXPECT_EQ(got[i].positionMm[k], ref[i].positionMm[k]) << i;
                    EXPECT_EQ(got[i].direction[k], ref[i].direction[k]) << i;
                } else {
                    EXPECT_NEAR(got[i].positionMm[k], ref[i].positionMm[k], 1e-5) << i;
                    EXPECT_NEAR(got[i].direction[k], ref[i].direction[k], 1e-6) << i;
                }
            }
        // The isovalue hint travels too: the run takes it from the header.
        const auto summary =
            nlohmann::json::parse(slurp(mDir / (std::string(out) + "-out") / "summary.json"));
        EXPECT_EQ(summary["isovalue_source"], "header");
    }
    // And back: TIFF -> NRRD keeps the z spacing and the origin.
    ASSERT_EQ(run("convert " + (mDir / "r.tif").string() + " " + (mDir / "back.nrrd").string())
                  .exitCode,
              0);
    const io::NrrdHeader h = io::readNrrdHeader(mDir / "back.nrrd");
    for (int d = 0; d < 3; ++d) {
        EXPECT_NEAR(h.geometry.spacingMm[d], 0.5, 1e-15);
        EXPECT_NEAR(h.geometry.originMm[d], origin[d], 1e-12);
    }
}

TEST_F(WorldGeometry, SpacingAndOriginOptionsForRunInfoAndConvert) {
    ASSERT_EQ(run("convert " + (mDir / "plain.nrrd").string() + " " + (mDir / "s.tif").string())
                  .exitCode,
              0);
    const std::string opts = " --spacing 0.5,0.5,2 --origin 1,2,3";
    const Result info =
        run("info " + (mDir / "s.tif").string() + opts, (mDir / "info.json").string());
    ASSERT_EQ(info.exitCode, 0) << info.err;
    const auto j = nlohmann::json::parse(slurp(mDir / "info.json"));
    EXPECT_EQ(j["spacing"], nlohmann::json({0.5, 0.5, 2.0}));
    EXPECT_EQ(j["origin"], nlohmann::json({1.0, 2.0, 3.0}));
    EXPECT_EQ(j["units"], "mm");
    EXPECT_EQ(j["directions"], nlohmann::json({{1.0, 0.0, 0.0}, {0.0, 1.0, 0.0}, {0.0, 0.0, 1.0}}));
    const Result c = run("convert " + (mDir / "s.tif").string() + " " +
                         (mDir / "o.nrrd").string() + opts);
    ASSERT_EQ(c.exitCode, 0) << c.err;
    const io::NrrdHeader h = io::readNrrdHeader(mDir / "o.nrrd");
    EXPECT_EQ(h.geometry.spacingMm, (Vec3d{0.5, 0.5, 2.0}));
    EXPECT_EQ(h.geometry.originMm, (Vec3d{1, 2, 3}));
    const Result r = run("run " + (mDir / "o.nrrd").string() + " -o " + (mDir / "ro").string() +
                         " --origin -1,-2,-3");
    ASSERT_EQ(r.exitCode, 0) << r.err;
    const auto s = nlohmann::json::parse(slurp(mDir / "ro" / "summary.json"));
    EXPECT_EQ(s["origin"], nlohmann::json({-1.0, -2.0, -3.0}));

    // A header without spacing: its warning comes once per command, and not at all with
    // --spacing.
    std::string text = slurp(mDir / "plain.nrrd");
    text = replaced(text, "space directions: (1,0,0) (0,1,0) (0,0,1)\n"
                          "space units: \"mm\" \"mm\" \"mm\"\n", "");
    text = replaced(text, "space origin: (0,0,0)\n", "");
    text = replaced(text, "space dimension: 3\n", "");
    std::ofstream(mDir / "nospacing.nrrd", std::ios::binary) << text;
    for (const std::string& command :
         {"info " + (mDir / "nospacing.nrrd").string(),
          "run " + (mDir / "nospacing.nrrd").string() + " -o " + (mDir / "w").string(),
          "convert " + (mDir / "nospacing.nrrd").string() + " " + (mDir / "w.mha").string()}) {
        SCOPED_TRACE(command);
        const Result w = run(command);
        ASSERT_EQ(w.exitCode, 0) << w.err;
        EXPECT_EQ(occurrences(w.err, "warning"), 1u) << w.err;
        const Result quiet = run(command + " --spacing 1,1,1");
        ASSERT_EQ(quiet.exitCode, 0) << quiet.err;
        EXPECT_EQ(quiet.err.find("warning"), std::string::npos) << quiet.err;
    }
}

TEST_F(WorldGeometry, ATiffStackWithoutMetadataWarnsOncePerCommand) {
    // Slices as a scanner writes them: samples, no resolution, no description.
    const Volume v = synthesize(mSpec).scalar;
    const fs::path dir = mDir / "bare";
    fs::create_directories(dir);
    const auto* samples = reinterpret_cast<const float*>(v.bytes());
    for (Index z = 0; z < mSpec.dims.z; ++z) {
        const std::string name = (dir / ("s" + std::to_string(z) + ".tif")).string();
        TIFF* tif = TIFFOpen(name.c_str(), "w");
        ASSERT_NE(tif, nullptr);
        TIFFSetField(tif, TIFFTAG_IMAGEWIDTH, std::uint32_t(mSpec.dims.x));
        TIFFSetField(tif, TIFFTAG_IMAGELENGTH, std::uint32_t(mSpec.dims.y));
        TIFFSetField(tif, TIFFTAG_BITSPERSAMPLE, 32);
        TIFFSetField(tif, TIFFTAG_SAMPLESPERPIXEL, 1);
        TIFFSetField(tif, TIFFTAG_SAMPLEFORMAT, SAMPLEFORMAT_IEEEFP);
        TIFFSetField(tif, TIFFTAG_PHOTOMETRIC, PHOTOMETRIC_MINISBLACK);
        TIFFSetField(tif, TIFFTAG_ROWSPERSTRIP, std::uint32_t(mSpec.dims.y));
        std::vector<float> plane(samples + z * mSpec.dims.x * mSpec.dims.y,
                                 samples + (z + 1) * mSpec.dims.x * mSpec.dims.y);
        ASSERT_GE(TIFFWriteEncodedStrip(tif, 0, plane.data(),
                                        static_cast<tmsize_t>(plane.size() * sizeof(float))),
                  0);
        TIFFClose(tif);
    }
    for (const std::string& command :
         {"info " + dir.string(), "run " + dir.string() + " -o " + (mDir / "w").string(),
          "convert " + dir.string() + " " + (mDir / "w.nrrd").string()}) {
        SCOPED_TRACE(command);
        const Result w = run(command);
        ASSERT_EQ(w.exitCode, 0) << w.err;
        EXPECT_EQ(occurrences(w.err, "warning"), 1u) << w.err;
        EXPECT_NE(w.err.find("--spacing"), std::string::npos) << w.err;
        const Result quiet = run(command + " --spacing 0.5,0.5,2");
        ASSERT_EQ(quiet.exitCode, 0) << quiet.err;
        EXPECT_EQ(quiet.err.find("warning"), std::string::npos) << quiet.err;
    }
    // The spacing given to convert is in the TIFF it writes, z included.
    ASSERT_EQ(run("convert " + dir.string() + " " + (mDir / "cal.tif").string() +
                  " --spacing 0.5,0.5,2 --origin 0,0,-7")
                  .exitCode,
              0);
    ASSERT_EQ(run("info " + (mDir / "cal.tif").string(), (mDir / "cal.json").string()).exitCode, 0);
    const auto j = nlohmann::json::parse(slurp(mDir / "cal.json"));
    EXPECT_EQ(j["spacing"], nlohmann::json({0.5, 0.5, 2.0}));
    EXPECT_EQ(j["origin"], nlohmann::json({0.0, 0.0, -7.0}));
}

TEST_F(WorldGeometry, BadGeometryIsOneErrorNamingTheFile) {
    const std::string plain = slurp(mDir / "plain.nrrd");
    const std::string dirs = "space directions: (1,0,0) (0,1,0) (0,0,1)\n";
    struct Case {
        std::string name, from, to, message;
    };
    const std::vector<Case> cases = {
        {"sheared.nrrd", dirs, "space directions: (1,0,0) (0.3,1,0) (0,0,1)\n",
         "space directions are not at right angles"},
        {"degenerate.nrrd", dirs, "space directions: (1,0,0) (1,0,0) (0,0,1)\n",
         "space directions are not at right angles"},
        {"units.nrrd", "space units: \"mm\" \"mm\" \"mm\"", "space units: \"mm\" \"ft\" \"mm\"",
         "space units: unknown unit 'ft'"},
    };
    for (const Case& c : cases) {
        SCOPED_TRACE(c.name);
        const fs::path p = mDir / c.name;
        std::ofstream(p, std::ios::binary) << replaced(plain, c.from, c.to);
        for (const std::string& command :
             {"info " + p.string(), "run " + p.string() + " -o " + (mDir / "out").string(),
              "convert " + p.string() + " " + (mDir / "out.mha").string()}) {
            const Result r = run(command);
            EXPECT_EQ(r.exitCode, 2) << command;
            EXPECT_EQ(r.err.rfind("sharpct: error: " + p.string() + ": ", 0), 0u) << r.err;
            EXPECT_NE(r.err.find(c.message), std::string::npos) << r.err;
            EXPECT_FALSE(fs::exists(mDir / "out") && !fs::is_empty(mDir / "out"));
            EXPECT_FALSE(fs::exists(mDir / "out.mha"));
        }
    }
    // MetaImage: a singular TransformMatrix, and an AnatomicalOrientation that names an axis
    // twice.
    ASSERT_EQ(run("convert " + (mDir / "plain.nrrd").string() + " " + (mDir / "m.mha").string())
                  .exitCode,
              0);
    const std::string mha = slurp(mDir / "m.mha");
    const std::vector<Case> meta = {
        {"singular.mha", "TransformMatrix = 1 0 0 0 1 0 0 0 1", "TransformMatrix = 1 0 0 1 0 0 0 0 1",
         "not at right angles"},
        {"code.mha", "AnatomicalOrientation = RAI", "AnatomicalOrientation = RRI",
         "AnatomicalOrientation"},
    };
    for (const Case& c : meta) {
        SCOPED_TRACE(c.name);
        const fs::path p = mDir / c.name;
        std::ofstream(p, std::ios::binary) << replaced(mha, c.from, c.to);
        const Result r = run("info " + p.string());
        EXPECT_EQ(r.exitCode, 2);
        EXPECT_EQ(r.err.rfind("sharpct: error: " + p.string() + ": ", 0), 0u) << r.err;
        EXPECT_NE(r.err.find(c.message), std::string::npos) << r.err;
    }
}

TEST_F(WorldGeometry, MetaImageOrientationCodesFollowItk) {
    // Without TransformMatrix, AnatomicalOrientation gives the directions (ITK's convention:
    // RAI is the identity in LPS); the writer derives the code from the directions.
    ASSERT_EQ(run("convert " + (mDir / "plain.nrrd").string() + " " + (mDir / "m.mha").string())
                  .exitCode,
              0);
    std::string mha = replaced(slurp(mDir / "m.mha"), "TransformMatrix = 1 0 0 0 1 0 0 0 1\n", "");
    mha = replaced(mha, "AnatomicalOrientation = RAI", "AnatomicalOrientation = LPS");
    std::ofstream(mDir / "lps.mha", std::ios::binary) << mha;
    ASSERT_EQ(run("convert " + (mDir / "lps.mha").string() + " " + (mDir / "lps2.mha").string())
                  .exitCode,
              0);
    const std::string back = slurp(mDir / "lps2.mha");
    EXPECT_NE(back.find("TransformMatrix = -1 0 0 0 -1 0 0 0 -1\n"), std::string::npos);
    EXPECT_NE(back.find("AnatomicalOrientation = LPS\n"), std::string::npos);
    // Through NRRD the directions stay.
    ASSERT_EQ(run("convert " + (mDir / "lps2.mha").string() + " " + (mDir / "lps.nrrd").string())
                  .exitCode,
              0);
    EXPECT_EQ(io::readNrrdHeader(mDir / "lps.nrrd").geometry.directions,
              (Mat{{{-1, 0, 0}, {0, -1, 0}, {0, 0, -1}}}));
}

TEST_F(WorldGeometry, RotatedGridOutputsAreTheSameForEveryEngineAndItsGradientsTurn) {
    const std::string all = " --write vertices,gradients";
    features(mDir / "plain.nrrd", "plain-out", all);
    const Vec3d origin{1.0, 2.0, 3.0};
    const Mat dirs = rotation();
    const fs::path in = micrometreCopy("rotated.nrrd", dirs, origin);
    features(in, "stream", all);
    features(in, "core", all + " --in-core");
    features(in, "bricks", all + " --brick 16,16,8 --threads 1");
    for (const char* f : {"features.ply", "vertices.ply", "gradients.h5"}) {
        const std::string ref = slurp(mDir / "stream" / f);
        EXPECT_FALSE(ref.empty()) << f;
        EXPECT_TRUE(ref == slurp(mDir / "core" / f)) << f;
        EXPECT_TRUE(ref == slurp(mDir / "bricks" / f)) << f;
    }
    // gradients.h5 holds world gradients: D times the grid-frame gradient, which on the
    // 0.5 mm grid is twice the plain one; its attributes say how the grid lies.
    const io::GradientH5Contents plain = io::readGradientH5(mDir / "plain-out" / "gradients.h5");
    const io::GradientH5Contents got = io::readGradientH5(mDir / "stream" / "gradients.h5");
    ASSERT_EQ(got.gradient.size(), plain.gradient.size());
    for (int d = 0; d < 3; ++d)
        for (int k = 0; k < 3; ++k) EXPECT_NEAR(got.geom.directions[d][k], dirs[d][k], 1e-12);
    EXPECT_TRUE(plain.geom.axisAligned());
    std::size_t compared = 0;
    for (std::size_t i = 0; i < got.gradient.size(); i += 3) {
        const Vec3d g{2.0 * plain.gradient[i], 2.0 * plain.gradient[i + 1],
                      2.0 * plain.gradient[i + 2]};
        if (g[0] == 0 && g[1] == 0 && g[2] == 0) continue;
        const Vec3d w = apply(dirs, g);
        for (int k = 0; k < 3; ++k) EXPECT_NEAR(got.gradient[i + k], w[k], 1e-5) << i;
        ++compared;
    }
    EXPECT_GT(compared, 1000u);
}
