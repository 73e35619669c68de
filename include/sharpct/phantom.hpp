/// @file phantom.hpp
/// @brief CT phantoms of machined parts with exact ground truth: the volumes sharpct's
///        accuracy on realistic scans is measured on (the scorer is score.hpp).
///
/// A part is a CSG solid (boxes, steps, pockets, through-holes, bosses, 45-degree chamfers,
/// fillets) in a local frame. It is scaled to the volume, rotated and moved by a sub-voxel
/// offset, then "scanned" the way a CT scanner makes a volume:
/// 1. exact partial volume: each sample is the fraction of its voxel box inside the part
///    (closed form where one face crosses the voxel, adaptive subdivision near edges);
/// 2. a Gaussian point-spread function, sigma in voxels per axis;
/// 3. optional cupping (beam hardening: the material value drops by `cupping` towards the
///    scan axis, the grid's z axis through its centre, quadratically in the radius) and ring
///    artefacts (rings about the scan axis of random radius and sign, amplitude `rings`);
/// 4. Gaussian noise of standard deviation `noise` x contrast, white or correlated over
///    `noiseCorrelationVoxels`;
/// 5. stored as uint16 (air 10000, material 40000) or float (air 0, material 1).
/// Samples depend only on the spec (seeded, per-voxel noise), never on threads.
///
/// The ground truth (PhantomTruth) is computed from the same CSG, in world millimetres:
/// every sharp edge as a polyline sampled at most a tenth of the smallest spacing apart, with
/// its dihedral angle and whether it is convex; every corner (where edges meet at an angle);
/// every fillet, where a correct method finds no feature.
#pragma once

#include "sharpct/grid.hpp"
#include "sharpct/volume.hpp"

#include <nlohmann/json.hpp>

#include <cstdint>
#include <string>
#include <vector>

namespace sharpct {

/// What to scan. Defaults: the machined block, 160^3 voxels of 0.1 mm, unrotated, a PSF of
/// 0.8 voxel, noise 1.5 % of contrast, uint16.
struct PhantomSpec {
    std::string part = "block";            ///< one of phantomPartNames()
    Index3 dims{160, 160, 160};            ///< vertex counts
    Vec3d spacingMm{0.1, 0.1, 0.1};
    Vec3d originMm{0.0, 0.0, 0.0};
    Vec3d rotationAxis{0.0, 0.0, 1.0};     ///< the part's orientation: a rotation about this
    double rotationDeg = 0.0;              ///< axis by this angle
    Vec3d offsetVoxels{0.0, 0.0, 0.0};     ///< shift of the part's centre from the grid's
    /// Size: the part's bounding sphere takes this share of the largest sphere that keeps
    /// 10 voxels (4 sigmas of the widest PSF, and 4 more) from every face of the grid.
    double fill = 0.9;
    Vec3d psfSigmaVoxels{0.8, 0.8, 0.8};   ///< 0 on an axis: no blur along it
    double noise = 0.015;                  ///< Gaussian noise sigma, fraction of contrast
    double noiseCorrelationVoxels = 0.0;   ///< > 0: noise blurred by a Gaussian of this sigma
    double cupping = 0.0;                  ///< material value drop at the scan axis, fraction
    double rings = 0.0;                    ///< ring artefact amplitude, fraction of contrast
    std::uint64_t seed = 1;                ///< noise and ring seed
    ScalarType type = ScalarType::UInt16;  ///< UInt16 or Float32
};

/// Names of the parts: "box" (a plain block: 12 edges, 8 corners), "block" (a machined block:
/// step, pocket, through-hole, boss, chamfer, fillet), "bracket" (an L-bracket: holes, a
/// slot, a chamfer and a concave fillet).
std::vector<std::string> phantomPartNames();

/// Throws ValueError unless the spec can be made (known part, dims >= 24, positive finite
/// spacing, non-zero axis, psf in [0, 1.5], noise in [0, 1], cupping in [0, 0.5], rings in
/// [0, 0.5], fill in (0, 1], Float32 or UInt16, and the part fits with its margin).
void validatePhantomSpec(const PhantomSpec& spec);

/// Air and material values of the stored samples.
double phantomAirValue(ScalarType type);
double phantomMaterialValue(ScalarType type);

/// A sharp edge of the part.
struct TruthEdge {
    std::vector<Vec3d> pointsMm;  ///< the curve, in order; closed curves repeat no point
    double dihedralDeg = 90.0;    ///< angle between the faces, through the material (convex)
                                  ///< or through the air (concave): in (0, 180)
    bool convex = true;
    bool closed = false;          ///< the last point joins the first
};

struct TruthCorner {
    Vec3d positionMm{};
    int convexEdges = 0, concaveEdges = 0;  ///< sharp edges that meet there
};

/// A fillet: a smooth blend along a cylinder of the part (axis from a to b), where the
/// surface has no sharp feature.
struct TruthFillet {
    Vec3d axisFromMm{}, axisToMm{};
    double radiusMm = 0.0;
};

struct PhantomTruth {
    std::string part;
    GridGeometry geometry;
    double isovalue = 0.0;  ///< halfway between air and material (stored units)
    std::vector<TruthEdge> edges;
    std::vector<TruthCorner> corners;
    std::vector<TruthFillet> fillets;
    nlohmann::json spec;    ///< the spec it was made from (phantomSpecJson)
};

/// The ground truth of a spec (validates it). Cost: well under a second.
PhantomTruth phantomTruth(const PhantomSpec& spec);

/// The scanned volume (validates the spec). Memory: 4 bytes a voxel besides the samples.
/// Cost: about a second for 160^3 on two cores, mostly the PSF.
Volume makePhantom(const PhantomSpec& spec);

nlohmann::json phantomSpecJson(const PhantomSpec& spec);
/// The truth as JSON ("format": "sharpct-phantom-truth", version 1), and back. truthFromJson
/// throws FormatError (naming `source`) on anything else.
nlohmann::json truthToJson(const PhantomTruth& truth);
PhantomTruth truthFromJson(const nlohmann::json& j, const std::string& source);

}  // namespace sharpct
