// CT phantoms: the parts, their placement, and the simulated scan (phantom.hpp).
#include "sharpct/phantom.hpp"

#include "phantom_csg.hpp"

#include <oneapi/tbb/parallel_for.h>

#include <Eigen/Geometry>

#include <algorithm>
#include <cmath>
#include <limits>

namespace sharpct {

using detail::PartModel;
using detail::Placement;
using detail::Solid;
using detail::V3;

namespace detail {

namespace {

// A machined block: a step down on +x, a pocket and a through-hole in the high top, a boss
// on the step, a 45-degree chamfer along the high top's front edge and a fillet on the
// vertical edge at (+x, -y). Subtracted tools overhang the block, so no two faces coincide.
PartModel blockPart() {
    PartModel m;
    Solid& s = m.solid;
    int part = s.box({-0.5, -0.4, -0.25}, {0.5, 0.4, 0.25});
    part = s.subtract(part, s.box({0.15, -0.6, 0.05}, {0.7, 0.6, 0.5}));        // step
    part = s.subtract(part, s.box({-0.4, -0.3, 0.1}, {-0.15, -0.05, 0.5}));     // pocket
    part = s.subtract(part, s.cylinder({-0.275, 0.12, 0.0}, V3::UnitZ(), 0.11));  // hole
    part = s.subtract(part, s.halfSpace({0.0, -1.0, -1.0}, -0.55));              // chamfer
    const int corner = s.intersect(s.halfSpace({-1.0, 0.0, 0.0}, -0.37), s.halfSpace({0.0, 1.0, 0.0}, -0.27));
    part = s.subtract(part, s.subtract(corner, s.cylinder({0.37, -0.27, 0.0}, V3::UnitZ(), 0.13)));
    const int boss = s.intersect(s.cylinder({0.33, 0.15, 0.0}, V3::UnitZ(), 0.11),
                                 s.intersect(s.halfSpace(V3::UnitZ(), 0.2), s.halfSpace(-V3::UnitZ(), 0.0)));
    s.setRoot(s.unite(part, boss));
    m.lo = {-0.5, -0.4, -0.25};
    m.hi = {0.5, 0.4, 0.25};
    m.fillets.push_back({{0.37, -0.27, -0.25}, {0.37, -0.27, 0.05}, 0.13});
    return m;
}

// An L-bracket, centred on its bounding box: a base plate with two holes and a slot, an
// upright with a hole and a chamfered top edge, and a concave fillet where they meet. The
// profile is built in x-z, unbounded along y, and cut to |y| <= 0.3 once.
PartModel bracketPart() {
    PartModel m;
    Solid& s = m.solid;
    const double zc = 0.05;  // the bounding box's centre in z
    const V3 big(2.0, 2.0, 2.0);  // the profile's extent along y before the final cut
    auto slab = [&](double x0, double x1, double z0, double z1) {
        return s.box({x0, -big.y(), z0 - zc}, {x1, big.y(), z1 - zc});
    };
    // The L is one box less an overhanging cut-out: its outer faces are single planes.
    int part = s.subtract(slab(-0.5, 0.5, -0.3, 0.4), s.box({-0.32, -big.y(), -0.12 - zc}, {0.7, big.y(), 0.9 - zc}));
    const int filletBox = slab(-0.4, -0.22, -0.2, -0.02);
    part = s.unite(part, s.subtract(filletBox, s.cylinder({-0.22, 0.0, -0.02 - zc}, V3::UnitY(), 0.1)));
    part = s.subtract(part, s.cylinder({0.12, 0.16, 0.0}, V3::UnitZ(), 0.1));
    part = s.subtract(part, s.cylinder({0.12, -0.16, 0.0}, V3::UnitZ(), 0.1));
    part = s.subtract(part, s.box({0.32, -0.08, -1.0}, {0.7, 0.08, 1.0}));  // slot
    part = s.subtract(part, s.cylinder({0.0, 0.0, 0.17 - zc}, V3::UnitX(), 0.1));
    part = s.subtract(part, s.halfSpace({1.0, 0.0, -1.0}, -0.82 + zc));  // chamfer
    part = s.intersect(part, s.intersect(s.halfSpace(V3::UnitY(), 0.3), s.halfSpace(-V3::UnitY(), 0.3)));
    s.setRoot(part);
    m.lo = {-0.5, -0.3, -0.3 - zc};
    m.hi = {0.5, 0.3, 0.4 - zc};
    m.fillets.push_back({{-0.22, -0.3, -0.02 - zc}, {-0.22, 0.3, -0.02 - zc}, 0.1});
    return m;
}

PartModel boxPart() {
    PartModel m;
    m.lo = {-0.5, -0.35, -0.25};
    m.hi = {0.5, 0.35, 0.25};
    m.solid.setRoot(m.solid.box(m.lo, m.hi));
    return m;
}

}  // namespace

PartModel partModel(const std::string& name) {
    if (name == "box") return boxPart();
    if (name == "block") return blockPart();
    if (name == "bracket") return bracketPart();
    std::string names;
    for (const std::string& n : phantomPartNames()) names += " " + n;
    throw ValueError("phantom: unknown part '" + name + "' (parts:" + names + ")");
}

// Room between the part's bounding sphere and the grid's faces: 4 sigma of the widest PSF
// (1.5 voxels) and 4 voxels more. Fixed, so that the part's size in voxels does not change
// with the PSF.
constexpr double kMarginVoxels = 10.0;

Placement placePart(const PhantomSpec& spec, const PartModel& model) {
    Placement p;
    const V3 axis(spec.rotationAxis[0], spec.rotationAxis[1], spec.rotationAxis[2]);
    p.R = Eigen::AngleAxisd(spec.rotationDeg * M_PI / 180.0, axis.normalized()).toRotationMatrix();
    double room = std::numeric_limits<double>::infinity();
    for (int d = 0; d < 3; ++d) {
        const double s = spec.spacingMm[static_cast<std::size_t>(d)];
        const double margin = (kMarginVoxels + std::fabs(spec.offsetVoxels[static_cast<std::size_t>(d)])) * s;
        room = std::min(room, 0.5 * static_cast<double>(spec.dims[d] - 1) * s - margin);
        p.t[d] = spec.originMm[static_cast<std::size_t>(d)] +
                 (0.5 * static_cast<double>(spec.dims[d] - 1) + spec.offsetVoxels[static_cast<std::size_t>(d)]) * s;
    }
    p.scale = spec.fill * room / model.radius();
    return p;
}

}  // namespace detail

namespace {

/// The partial-volume scan: each voxel's fraction inside the solid. Blocks of voxels are
/// split until no primitive surface crosses them (filled at once) or they are one voxel; a
/// voxel crossed by one face gets the closed form, one crossed by more is subdivided down to
/// an eighth of a voxel and sampled at the cells' centres.
class Voxelizer {
public:
    Voxelizer(const Solid& solid, const GridGeometry& geom, float* out)
        : mSolid(solid), mGeom(geom), mOut(out) {}

    /// Fills planes [z0, z1) (thread-safe for disjoint ranges).
    void fillPlanes(Index z0, Index z1) const {
        std::vector<int> all(mSolid.primitives().size());
        for (std::size_t i = 0; i < all.size(); ++i) all[i] = static_cast<int>(i);
        std::vector<std::uint8_t> state(all.size(), 0);
        block({{0, 0, z0}, {mGeom.dims.x, mGeom.dims.y, z1}}, all, state);
    }

private:
    static constexpr int kMaxDepth = 3;
    /// A single curved face crossing a box is taken as its tangent plane when its radius is
    /// this many half-diagonals of the box or more (volume error below 1e-3 of the box).
    static constexpr double kFlatRadius = 40.0;

    // The primitives of `near` that a ball of radius `reach` about c meets; the others'
    // membership goes into state.
    std::vector<int> nearOf(const std::vector<int>& near, const V3& c, double reach,
                            std::vector<std::uint8_t>& state) const {
        std::vector<int> out;
        for (int i : near) {
            const double d = mSolid.primitives()[static_cast<std::size_t>(i)].distance(c);
            if (std::fabs(d) <= reach) out.push_back(i);
            else state[static_cast<std::size_t>(i)] = d < 0.0;
        }
        return out;
    }

    void block(const Box& b, const std::vector<int>& parentNear, std::vector<std::uint8_t>& state) const {
        V3 lo, hi;
        for (int d = 0; d < 3; ++d) {
            const double s = mGeom.spacingMm[static_cast<std::size_t>(d)], o = mGeom.originMm[static_cast<std::size_t>(d)];
            lo[d] = o + (static_cast<double>(b.lo[d]) - 0.5) * s;
            hi[d] = o + (static_cast<double>(b.hi[d]) - 0.5) * s;
        }
        const std::vector<int> near = nearOf(parentNear, 0.5 * (lo + hi), 0.5 * (hi - lo).norm(), state);
        if (near.empty() || b.count() == 1) {
            const float value = near.empty() ? (mSolid.insideGiven(state) ? 1.0f : 0.0f)
                                             : static_cast<float>(fraction(lo, hi, near, state, 0));
            forEach(b, [&](const Index3& p) { mOut[mGeom.linearVertex(p)] = value; });
            return;
        }
        int axis = 0;
        for (int d = 1; d < 3; ++d)
            if (b.size()[d] > b.size()[axis]) axis = d;
        Box first = b, second = b;
        first.hi[axis] = second.lo[axis] = b.lo[axis] + b.size()[axis] / 2;
        block(first, near, state);
        block(second, near, state);
    }

    double fraction(const V3& lo, const V3& hi, const std::vector<int>& parentNear,
                    std::vector<std::uint8_t>& state, int depth) const {
        const V3 c = 0.5 * (lo + hi);
        const double reach = 0.5 * (hi - lo).norm();
        const std::vector<int> near = nearOf(parentNear, c, reach, state);
        if (near.empty()) return mSolid.insideGiven(state) ? 1.0 : 0.0;
        if (near.size() == 1) {
            const auto i = static_cast<std::size_t>(near[0]);
            const detail::Primitive& p = mSolid.primitives()[i];
            if (p.kind == detail::Primitive::HalfSpace || p.r >= kFlatRadius * reach) {
                state[i] = 1;
                const bool whenIn = mSolid.insideGiven(state);
                state[i] = 0;
                const bool whenOut = mSolid.insideGiven(state);
                if (whenIn == whenOut) return whenIn ? 1.0 : 0.0;
                // The face's (tangent) plane: {m.x <= m.c - distance(c)}.
                const V3 m = p.normal(c);
                const double f = detail::boxHalfSpaceFraction(hi - lo, m, m.dot(c) - p.distance(c) - m.dot(lo));
                return whenIn ? f : 1.0 - f;
            }
        }
        if (depth == kMaxDepth) {
            for (int i : near)
                state[static_cast<std::size_t>(i)] = mSolid.primitives()[static_cast<std::size_t>(i)].distance(c) < 0.0;
            return mSolid.insideGiven(state) ? 1.0 : 0.0;
        }
        double sum = 0.0;
        for (int k = 0; k < 8; ++k) {
            V3 a, b;
            for (int d = 0; d < 3; ++d) {
                const bool upper = (k >> d) & 1;
                a[d] = upper ? c[d] : lo[d];
                b[d] = upper ? hi[d] : c[d];
            }
            sum += fraction(a, b, near, state, depth + 1);
        }
        return sum / 8.0;
    }

    const Solid& mSolid;
    const GridGeometry& mGeom;
    float* mOut;
};

/// Normalised samples of a Gaussian of sigma (in samples), radius ceil(4 sigma).
std::vector<float> gaussianKernel(double sigma) {
    const int radius = static_cast<int>(std::ceil(4.0 * sigma));
    std::vector<double> w(static_cast<std::size_t>(2 * radius + 1));
    double sum = 0.0;
    for (int i = -radius; i <= radius; ++i) sum += w[static_cast<std::size_t>(i + radius)] = std::exp(-0.5 * i * i / (sigma * sigma));
    std::vector<float> k(w.size());
    for (std::size_t i = 0; i < w.size(); ++i) k[i] = static_cast<float>(w[i] / sum);
    return k;
}

/// Convolves v along one axis with a Gaussian of sigma samples (edge samples repeated).
void blurAxis(std::vector<float>& v, const Index3& n, int axis, double sigma) {
    if (sigma <= 0.0) return;
    const std::vector<float> k = gaussianKernel(sigma);
    const Index radius = static_cast<Index>(k.size() / 2), len = n[axis];
    const Index stride = axis == 0 ? 1 : (axis == 1 ? n.x : n.x * n.y);
    const int a = axis == 0 ? 1 : 0, b = axis == 2 ? 1 : 2;  // the other two axes
    tbb::parallel_for(Index(0), n[b], [&](Index j) {
        std::vector<float> line(static_cast<std::size_t>(len + 2 * radius));
        for (Index i = 0; i < n[a]; ++i) {
            Index3 start{0, 0, 0};
            start[a] = i;
            start[b] = j;
            float* base = v.data() + (start.x + n.x * (start.y + n.y * start.z));
            for (Index t = -radius; t < len + radius; ++t)
                line[static_cast<std::size_t>(t + radius)] = base[std::clamp<Index>(t, 0, len - 1) * stride];
            for (Index t = 0; t < len; ++t) {
                float s = 0.0f;
                for (std::size_t q = 0; q < k.size(); ++q) s += k[q] * line[static_cast<std::size_t>(t) + q];
                base[t * stride] = s;
            }
        }
    });
}

/// Standard deviation of white noise of unit variance after blurAxis with sigma.
double blurredNoiseScale(double sigma) {
    if (sigma <= 0.0) return 1.0;
    double sum2 = 0.0;
    for (float w : gaussianKernel(sigma)) sum2 += double(w) * w;
    return std::sqrt(sum2);
}

std::uint64_t splitmix64(std::uint64_t x) {
    x += 0x9E3779B97F4A7C15ull;
    x = (x ^ (x >> 30)) * 0xBF58476D1CE4E5B9ull;
    x = (x ^ (x >> 27)) * 0x94D049BB133111EBull;
    return x ^ (x >> 31);
}

/// A standard normal sample that depends only on (seed, stream, index).
double gaussianSample(std::uint64_t seed, std::uint64_t stream, std::uint64_t index) {
    const std::uint64_t h = splitmix64(splitmix64(seed ^ (stream << 56)) ^ index);
    const double u1 = (static_cast<double>(h >> 11) + 0.5) * 0x1.0p-53;
    const double u2 = static_cast<double>(splitmix64(h) >> 11) * 0x1.0p-53;
    return std::sqrt(-2.0 * std::log(u1)) * std::cos(2.0 * M_PI * u2);
}

/// Noise field, sigma 1, white or blurred over `correlation` voxels and renormalised.
std::vector<float> noiseField(const PhantomSpec& spec) {
    const Index3 n = spec.dims;
    std::vector<float> noise(static_cast<std::size_t>(n.volume()));
    tbb::parallel_for(Index(0), n.z, [&](Index z) {
        const Index plane = n.x * n.y;
        for (Index i = z * plane; i < (z + 1) * plane; ++i)
            noise[static_cast<std::size_t>(i)] = static_cast<float>(gaussianSample(spec.seed, 1, static_cast<std::uint64_t>(i)));
    });
    const double c = spec.noiseCorrelationVoxels;
    if (c > 0.0) {
        for (int axis = 0; axis < 3; ++axis) blurAxis(noise, n, axis, c);
        const auto gain = static_cast<float>(1.0 / std::pow(blurredNoiseScale(c), 3));
        for (float& v : noise) v *= gain;
    }
    return noise;
}

/// Ring artefacts about the scan axis: offsets (fraction of contrast) by radius in mm.
struct Rings {
    std::vector<double> radiusMm, amplitude;
    double widthMm = 0.0;
    double at(double rho) const {
        double s = 0.0;
        for (std::size_t k = 0; k < radiusMm.size(); ++k) {
            const double u = (rho - radiusMm[k]) / widthMm;
            s += amplitude[k] * std::exp(-0.5 * u * u);
        }
        return s;
    }
};

Rings makeRings(const PhantomSpec& spec, double maxRadiusMm) {
    Rings r;
    if (spec.rings <= 0.0) return r;
    r.widthMm = 0.6 * std::min(spec.spacingMm[0], spec.spacingMm[1]);
    for (std::uint64_t k = 0; k < 8; ++k) {
        const std::uint64_t h = splitmix64(spec.seed ^ (0xA5A5ull + k));
        r.radiusMm.push_back(maxRadiusMm * static_cast<double>(h >> 11) * 0x1.0p-53);
        const double size = 0.5 + 0.5 * static_cast<double>(splitmix64(h) >> 11) * 0x1.0p-53;
        r.amplitude.push_back(((h & 1) ? 1.0 : -1.0) * size * spec.rings);
    }
    return r;
}

}  // namespace

std::vector<std::string> phantomPartNames() { return {"box", "block", "bracket"}; }

double phantomAirValue(ScalarType type) { return type == ScalarType::UInt16 ? 10000.0 : 0.0; }
double phantomMaterialValue(ScalarType type) { return type == ScalarType::UInt16 ? 40000.0 : 1.0; }

void validatePhantomSpec(const PhantomSpec& spec) {
    const PartModel model = detail::partModel(spec.part);
    auto finite = [](double v) { return std::isfinite(v); };
    for (int d = 0; d < 3; ++d) {
        const auto i = static_cast<std::size_t>(d);
        if (spec.dims[d] < 24) throw ValueError("phantom: dims must be at least 24 per axis");
        if (!(spec.spacingMm[i] > 0.0) || !finite(spec.spacingMm[i]))
            throw ValueError("phantom: spacing must be positive and finite");
        if (!finite(spec.originMm[i]) || !finite(spec.offsetVoxels[i]) || !finite(spec.rotationAxis[i]))
            throw ValueError("phantom: origin, offset and rotation axis must be finite");
        if (!(spec.psfSigmaVoxels[i] >= 0.0 && spec.psfSigmaVoxels[i] <= 1.5))
            throw ValueError("phantom: --psf must be in [0, 1.5] voxels");
    }
    if (V3(spec.rotationAxis[0], spec.rotationAxis[1], spec.rotationAxis[2]).norm() == 0.0)
        throw ValueError("phantom: the rotation axis must not be zero");
    if (!finite(spec.rotationDeg)) throw ValueError("phantom: the rotation angle must be finite");
    if (!(spec.noise >= 0.0 && spec.noise <= 1.0)) throw ValueError("phantom: --noise must be in [0, 1]");
    if (!(spec.noiseCorrelationVoxels >= 0.0 && spec.noiseCorrelationVoxels <= 4.0))
        throw ValueError("phantom: --noise-correlation must be in [0, 4] voxels");
    if (!(spec.cupping >= 0.0 && spec.cupping <= 0.5)) throw ValueError("phantom: --cupping must be in [0, 0.5]");
    if (!(spec.rings >= 0.0 && spec.rings <= 0.5)) throw ValueError("phantom: --rings must be in [0, 0.5]");
    if (!(spec.fill > 0.0 && spec.fill <= 1.0)) throw ValueError("phantom: --fill must be in (0, 1]");
    if (spec.type != ScalarType::UInt16 && spec.type != ScalarType::Float32)
        throw ValueError("phantom: the sample type must be uint16 or float");
    const double largest = std::max({spec.spacingMm[0], spec.spacingMm[1], spec.spacingMm[2]});
    if (!(detail::placePart(spec, model).scale * model.radius() >= 6.0 * largest))
        throw ValueError("phantom: the grid is too small for the part (under 12 voxels across "
                         "within the 10-voxel margin)");
}

Volume makePhantom(const PhantomSpec& spec) {
    validatePhantomSpec(spec);
    const PartModel model = detail::partModel(spec.part);
    const Placement place = detail::placePart(spec, model);
    const Solid solid = model.solid.transformed(place.scale, place.R, place.t);
    const GridGeometry geom{spec.dims, spec.spacingMm, spec.originMm};
    const Index3 n = spec.dims;

    std::vector<float> signal(static_cast<std::size_t>(n.volume()));
    const Voxelizer voxelizer(solid, geom, signal.data());
    tbb::parallel_for(Index(0), (n.z + 3) / 4, [&](Index k) {
        voxelizer.fillPlanes(4 * k, std::min(n.z, 4 * k + 4));
    });
    for (int axis = 0; axis < 3; ++axis) blurAxis(signal, n, axis, spec.psfSigmaVoxels[static_cast<std::size_t>(axis)]);
    const std::vector<float> noise = spec.noise > 0.0 ? noiseField(spec) : std::vector<float>();

    const double air = phantomAirValue(spec.type), contrast = phantomMaterialValue(spec.type) - air;
    const double partRadius = place.scale * model.radius();
    const Rings rings = makeRings(spec, 1.2 * partRadius);
    const double cx = spec.originMm[0] + 0.5 * static_cast<double>(n.x - 1) * spec.spacingMm[0];
    const double cy = spec.originMm[1] + 0.5 * static_cast<double>(n.y - 1) * spec.spacingMm[1];

    Volume volume(geom, spec.type);
    volume.keyValues = {{"phantom", spec.part}};
    tbb::parallel_for(Index(0), n.z, [&](Index z) {
        for (Index y = 0; y < n.y; ++y) {
            const double dy = spec.originMm[1] + static_cast<double>(y) * spec.spacingMm[1] - cy;
            for (Index x = 0; x < n.x; ++x) {
                const double dx = spec.originMm[0] + static_cast<double>(x) * spec.spacingMm[0] - cx;
                const double rho2 = dx * dx + dy * dy;
                const auto i = static_cast<std::size_t>(geom.linearVertex({x, y, z}));
                const double cup = 1.0 - spec.cupping * std::max(0.0, 1.0 - rho2 / (partRadius * partRadius));
                double v = signal[i] * cup;
                if (spec.rings > 0.0) v += rings.at(std::sqrt(rho2));
                if (spec.noise > 0.0) v += spec.noise * noise[i];
                v = air + contrast * v;
                if (spec.type == ScalarType::UInt16)
                    volume.data<std::uint16_t>()[i] = static_cast<std::uint16_t>(std::clamp(std::round(v), 0.0, 65535.0));
                else
                    volume.data<float>()[i] = static_cast<float>(v);
            }
        }
    });
    return volume;
}

nlohmann::json phantomSpecJson(const PhantomSpec& spec) {
    return {{"part", spec.part},
            {"dims", {spec.dims.x, spec.dims.y, spec.dims.z}},
            {"spacing", spec.spacingMm},
            {"origin", spec.originMm},
            {"rotation_axis", spec.rotationAxis},
            {"rotation_deg", spec.rotationDeg},
            {"offset_voxels", spec.offsetVoxels},
            {"fill", spec.fill},
            {"psf_sigma_voxels", spec.psfSigmaVoxels},
            {"noise", spec.noise},
            {"noise_correlation_voxels", spec.noiseCorrelationVoxels},
            {"cupping", spec.cupping},
            {"rings", spec.rings},
            {"seed", spec.seed},
            {"dtype", scalarTypeName(spec.type)}};
}

}  // namespace sharpct
