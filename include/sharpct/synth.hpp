/// @file synth.hpp
/// @brief Synthetic test volumes with exact analytic gradients and known sharp features: the
///        six fields of Section 7.1 (Table 1) plus two small test fields.
///
/// Every field is built from distance functions in world millimetres: a distance-like field f
/// with f < 0 inside the object, f > 0 outside, |grad f| = 1 almost everywhere, and the object's
/// surface exactly at f = 0. The stored samples are f itself (float) or a CT-like affine map of
/// it (uint16, material bright); see SynthSpec::type.
///
/// Placement. Each field has a rotation axis w (SynthSpec::axis, normalised) and is rotationally
/// symmetric about it (cube, twocube and corner: symmetric in the sense of Table 1, faces
/// orthogonal or parallel to w). The local frame (u, v, w) is right-handed and deterministic:
/// e is the world axis with the smallest |w_i| (lowest index on ties), u = e - (e.w)w
/// normalised, v = w x u. The shape is centred at the centre c of the physical extent,
/// c = origin + (dims - 1) * spacing / 2, with origin (0,0,0).
///
/// Size. All Table 1 shapes fit in the ball of radius
///     S = min_d ((dims_d - 1) * spacing_d / 2 - 8 * spacing_d)
/// around c, so the isosurface keeps at least 8 voxels from every face of the grid for any axis.
/// With local coordinates q = (q_u, q_v, q_w), r = sqrt(q_u^2 + q_v^2), h = q_w:
///
/// | name      | f (mm)                                                               |
/// |-----------|----------------------------------------------------------------------|
/// | cube      | Linf(q) - a, a = 0.55S (edge 2a)                                     |
/// | twocube   | min(Linf(q + d), Linf(q - d)) - a, d = (a/2)(1,1,1) local, a = 0.38S |
/// | annulus   | max(abs(r - 0.6S) - 0.25S, abs(h) - 0.3S)                            |
/// | flange    | min(annulus pipe: r in [0.2S, 0.45S], abs(h) <= 0.75S;               |
/// |           |     annulus disk: r in [0.325S, 0.85S], abs(h) <= 0.15S)             |
/// | cone      | max(dcone(q), h - S/2) - 0.1S, apex at h = -S/2, half-angle 30 deg   |
/// | cannon    | max(dcone, eta1 - eta, abs(q - C) - R), R = (2/3) etaE               |
/// | planeedge | max(n1.q, n2.q), n1,2 = cos(b) u +- sin(b) v, b = 90 - angle/2       |
/// | corner    | max(n0.q, n1.q, n2.q), n_k 54.74 deg from w, 120 deg apart: octant   |
///
/// dcone is the signed distance to the infinite solid cone of half-angle 30 deg opening toward
/// +w (distance to the apex point behind the apex, so f is C1 outside the cone and the cone's
/// offset surface gets a spherical tip). Cone: the tip is a sphere of radius 0.1S (smooth, no
/// corner); the only sharp edge is the base circle, dihedral 60 deg. Cannon (eta = h - hApex,
/// distance from the apex along w; etaE = 1.6S, hApex = -0.8667 etaE): the cone cut by the
/// muzzle plane eta1 = 0.4 etaE and closed by the ball about C = apex + (2/3) etaE w of radius
/// R = (2/3) etaE, which meets the cone along the circle eta = etaE. Both circular edges have
/// the paper's obtuse dihedral of 120 deg (outward normals 60 deg apart). A max of distances
/// has creases only through the isosurface's own edges; a min with a tangent ball (an earlier
/// design) hid a crease just outside the surface, where exact and sampled gradients disagree. planeedge and corner are unbounded test fields (their
/// surface runs out of the grid); their edge line / corner passes through c.
///
/// Sample types. Float32: sample = f + noise (mm), isovalue 0. UInt16 (CT-like):
///     sample = round(25000 - (15000 / w) * clamp(f, -w, w) + noise), w = 10 * max spacing,
/// i.e. background 10000, material 40000, a linear ramp of half-width w (>= 10 voxels) around
/// the surface, and isovalue 25000. Since f is 1-Lipschitz, the plateaus start at least w from
/// the surface, so gradients near the isosurface are exact. As in real CT, rounding puts a
/// few samples within 1/(2B) mm of the surface (B = 15000 / w per mm) exactly on the isovalue;
/// float samples of the default fields never sit exactly on it.
#pragma once

#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "sharpct/grid.hpp"
#include "sharpct/volume.hpp"

namespace sharpct {

/// Isovalue, contrast and ramp of the uint16 mapping (see the file comment).
inline constexpr double kSynthUInt16Isovalue = 25000.0;
inline constexpr double kSynthUInt16Contrast = 15000.0;
inline constexpr double kSynthUInt16RampVoxels = 10.0;
/// Shapes keep at least this many voxels from every grid face (Table 1 fields).
inline constexpr double kSynthMarginVoxels = 8.0;

/// What to synthesise. Use defaultSynthSpec for a Table 1 row and adjust fields as needed.
struct SynthSpec {
    std::string name;                       ///< one of synthNames()
    Index3 dims;                            ///< vertex counts
    Vec3d spacingMm{1.0, 1.0, 1.0};         ///< grid spacing, millimetres
    Vec3d axis{0.0, 0.0, 1.0};              ///< rotation axis (normalised internally); any non-zero
    double noise = 0.0;                     ///< uniform noise in [-noise, noise), stored units
    std::uint64_t seed = 1;                 ///< noise seed; samples depend only on (seed, voxel)
    ScalarType type = ScalarType::Float32;  ///< Float32 or UInt16
    double edgeAngleDeg = 90.0;             ///< planeedge only: dihedral angle, in (0, 180)
};

/// Names of all fields: the Table 1 fields, then planeedge and corner.
std::vector<std::string> synthNames();

/// The Table 1 row for `name` (dims ASize^3, spacing, axis); planeedge and corner are 64^3,
/// spacing 1 mm, axis (1,2,3). Throws ValueError for an unknown name (message lists all names).
SynthSpec defaultSynthSpec(const std::string& name);

/// Throws ValueError unless `spec` can be synthesised: known name, dims >= 24 per axis, positive
/// finite spacing, finite non-zero axis, finite noise >= 0, Float32 or UInt16, and (planeedge)
/// an edge angle in (0, 180).
void validateSynthSpec(const SynthSpec& spec);

/// The noise-free analytic field of a spec, evaluated anywhere (world millimetres). Cheap to
/// copy; thread-safe. Slow path (one type-erased call per point): for tests and probes.
class SynthFunction {
  public:
    explicit SynthFunction(const SynthSpec& spec);  ///< validates the spec

    /// The distance-like field f (mm): negative inside, zero on the surface.
    double fieldMm(const Vec3d& pMm) const;
    /// The value the volume stores at pMm before noise and rounding (stored units).
    double value(const Vec3d& pMm) const;
    /// Gradient of value() per mm; the zero vector where it is discontinuous (two branches of
    /// a min/max within 1e-9 mm with different gradients, a medial axis, a uint16 plateau edge).
    Vec3d gradient(const Vec3d& pMm) const;
    /// Isovalue in stored units: 0 (Float32) or kSynthUInt16Isovalue (UInt16).
    double isovalue() const;
    const SynthSpec& spec() const;

    struct Impl;

  private:
    std::shared_ptr<const Impl> mImpl;
};

/// A synthesised volume with its analytic gradient.
struct SynthField {
    Volume scalar;    ///< spec.type samples; isovalueHint set; keyValues synth, axis, noise, seed
    Volume gradient;  ///< float, 3 components: gradient of the noise-free stored field, per mm
    double isovalue = 0.0;  ///< stored units (same as scalar.isovalueHint)
};

/// Build the whole volume (all z slices, in parallel). Memory: dims^3 samples plus 12 bytes a
/// voxel for the gradient.
SynthField synthesize(const SynthSpec& spec);

/// Fill z slices [z0, z1) into caller buffers, so huge volumes can be written slab by slab.
/// scalarOut holds (z1-z0)*nx*ny samples of spec.type (x fastest); gradOut, if not null,
/// (z1-z0)*nx*ny*3 floats (component fastest). The result does not depend on how [0, nz) is cut
/// into slabs: the noise of slice z comes from its own generator seeded by (seed, z).
void synthesizeSlab(const SynthSpec& spec, Index z0, Index z1, void* scalarOut, float* gradOut);

/// The true sharp features of the isosurface (world millimetres).
struct SharpFeatures {
    /// Sharp corners on the isosurface: convex corners, then (twocube) the saddle corners.
    std::vector<Vec3d> cornersMm;
    /// Distance to the nearest true sharp edge curve (segments, rays, lines, circles).
    std::function<double(const Vec3d&)> distanceToEdgeMm;
    /// Distance to the nearest true corner; +infinity for fields without corners.
    std::function<double(const Vec3d&)> distanceToCornerMm;
};

/// True features per field: cube 8 corners, 12 edges; twocube 14 convex + 6 saddle corners and
/// 30 edges (24 convex, 6 concave); annulus 4 circles; flange 8 circles (2 concave); cone the base
/// circle (tip smooth, no corner); cannon the muzzle circle; planeedge one line; corner one point
/// and 3 rays. Validates the spec.
SharpFeatures sharpFeatures(const SynthSpec& spec);

/// Points along every true sharp edge, at most stepMm apart (end points included; lines and rays
/// clipped to the grid's physical box). Throws ValueError unless stepMm > 0.
std::vector<Vec3d> edgeSamplePointsMm(const SynthSpec& spec, double stepMm);

}  // namespace sharpct
