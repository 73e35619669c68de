// Ground truth of the CT phantoms (phantom.hpp): the sharp edges and corners of a CSG part.
//
// Every sharp edge lies on the intersection curve of two primitive surfaces, so the curves of
// every pair (plane-plane lines, plane-cylinder circles, ellipses and lines) are sampled and
// each sample is tested: on the solid's surface, and with the solid filling a wedge around the
// curve (tested on a small circle about it) whose angle is not 180 degrees. Runs of such
// samples are the edges, their ends refined by bisection; corners are where edge ends meet at
// an angle. Cylinder-cylinder curves are not sampled: no part has an edge there.
#include "sharpct/phantom.hpp"

#include "line_clip.hpp"
#include "phantom_csg.hpp"

#include <Eigen/Geometry>

#include <algorithm>
#include <cmath>
#include <functional>

namespace sharpct {

using detail::PartModel;
using detail::Primitive;
using detail::Solid;
using detail::V3;

namespace {

constexpr int kWedgeSamples = 64;
/// Wedges within this of a half-turn are smooth surface, not an edge.
constexpr double kFlatWedgeDeg = 20.0;

/// A curve p(t), t in [t0, t1] (periodic: the end joins the start), on primitives i and j.
struct Curve {
    std::function<V3(double)> at;
    double t0 = 0.0, t1 = 1.0;
    bool periodic = false;
    int samples = 2;
    int i = 0, j = 0;
};

class EdgeFinder {
public:
    EdgeFinder(const Solid& solid, double stepMm, double scaleMm)
        : mSolid(solid), mStep(stepMm), mWedgeRadius(1e-4 * stepMm), mOnSurface(1e-9 * scaleMm) {}

    /// The material angle (degrees) of the wedge at p, or 0 if p is not on a sharp edge of the
    /// surfaces i and j.
    double wedgeDeg(const V3& p, int i, int j) const {
        if (std::fabs(mSolid.value(p)) > mOnSurface) return 0.0;
        const Primitive& a = prim(i);
        const Primitive& b = prim(j);
        const V3 tangent = a.normal(p).cross(b.normal(p));
        if (tangent.norm() < 1e-9) return 0.0;
        const V3 e1 = tangent.normalized().unitOrthogonal();
        const V3 e2 = tangent.normalized().cross(e1);
        int insideCount = 0, transitions = 0;
        bool first = false, last = false;
        for (int k = 0; k < kWedgeSamples; ++k) {
            const double phi = 2.0 * M_PI * k / kWedgeSamples;
            const bool in = mSolid.inside(p + mWedgeRadius * (std::cos(phi) * e1 + std::sin(phi) * e2));
            insideCount += in;
            if (k == 0) first = in;
            else transitions += in != last;
            last = in;
        }
        transitions += first != last;
        const double wedge = 360.0 * insideCount / kWedgeSamples;
        if (transitions != 2 || std::fabs(wedge - 180.0) < kFlatWedgeDeg) return 0.0;
        return wedge;
    }

    /// The edges on one curve, appended to `out`.
    void trace(const Curve& c, std::vector<TruthEdge>& out) const {
        const int n = c.samples;
        std::vector<double> t(static_cast<std::size_t>(n));
        std::vector<std::uint8_t> valid(static_cast<std::size_t>(n));
        for (int k = 0; k < n; ++k) {
            t[static_cast<std::size_t>(k)] = c.t0 + (c.t1 - c.t0) * k / (c.periodic ? n : n - 1);
            valid[static_cast<std::size_t>(k)] = wedgeDeg(c.at(t[static_cast<std::size_t>(k)]), c.i, c.j) > 0.0;
        }
        const bool all = std::all_of(valid.begin(), valid.end(), [](std::uint8_t v) { return v != 0; });
        if (all && c.periodic) {
            TruthEdge e = describe(c, t.front());
            for (double tk : t) e.pointsMm.push_back(toArray(c.at(tk)));
            e.closed = true;
            out.push_back(e);
            return;
        }
        // Start after an invalid sample so that no run of a periodic curve is cut in two.
        int start = 0;
        if (c.periodic) while (valid[static_cast<std::size_t>(start)]) ++start;
        const double period = c.t1 - c.t0;
        for (int m = 0; m < n;) {
            const int k = (start + m) % n;
            if (!valid[static_cast<std::size_t>(k)]) {
                ++m;
                continue;
            }
            int len = 0;
            while (m + len < n && valid[static_cast<std::size_t>((start + m + len) % n)]) ++len;
            // Parameters of the run, unwrapped, with the invalid neighbours either side.
            std::vector<double> run;
            for (int q = 0; q < len; ++q) {
                const int idx = start + m + q;
                run.push_back(t[static_cast<std::size_t>(idx % n)] + (idx >= n ? period : 0.0));
            }
            const double dt = (c.t1 - c.t0) / (c.periodic ? n : n - 1);
            addRun(c, run, dt, out);
            m += len;
        }
    }

private:
    const Primitive& prim(int i) const { return mSolid.primitives()[static_cast<std::size_t>(i)]; }
    static Vec3d toArray(const V3& p) { return {p.x(), p.y(), p.z()}; }

    /// Dihedral angle and convexity from the wedge at parameter t and the two normals.
    TruthEdge describe(const Curve& c, double t) const {
        const V3 p = c.at(t);
        const double wedge = wedgeDeg(p, c.i, c.j);
        const double theta = std::acos(std::min(1.0, std::fabs(prim(c.i).normal(p).dot(prim(c.j).normal(p))))) * 180.0 / M_PI;
        double best = theta;
        for (double a : {180.0 - theta, 180.0 + theta, 360.0 - theta})
            if (std::fabs(a - wedge) < std::fabs(best - wedge)) best = a;
        TruthEdge e;
        e.convex = best < 180.0;
        e.dihedralDeg = e.convex ? best : 360.0 - best;
        return e;
    }

    /// Where the edge ends between a valid and an invalid parameter, by bisection.
    double refineEnd(const Curve& c, double valid, double invalid) const {
        for (int k = 0; k < 40; ++k) {
            const double mid = 0.5 * (valid + invalid);
            (wedgeDeg(c.at(mid), c.i, c.j) > 0.0 ? valid : invalid) = mid;
        }
        return valid;
    }

    void addRun(const Curve& c, const std::vector<double>& run, double dt, std::vector<TruthEdge>& out) const {
        const bool openStart = c.periodic || run.front() - dt >= c.t0 - 1e-12;
        const bool openEnd = c.periodic || run.back() + dt <= c.t1 + 1e-12;
        const double a = openStart ? refineEnd(c, run.front(), run.front() - dt) : run.front();
        const double b = openEnd ? refineEnd(c, run.back(), run.back() + dt) : run.back();
        TruthEdge e = describe(c, run[run.size() / 2]);
        e.pointsMm.push_back(toArray(c.at(a)));
        for (double tk : run)
            if (tk > a && tk < b) e.pointsMm.push_back(toArray(c.at(tk)));
        e.pointsMm.push_back(toArray(c.at(b)));
        // Slivers of a fraction of a sample (numerical, where curves graze a corner) are not
        // edges.
        if ((c.at(b) - c.at(a)).norm() >= 0.5 * mStep || run.size() > 2) out.push_back(e);
    }

    const Solid& mSolid;
    double mStep, mWedgeRadius, mOnSurface;
};

void addLine(const V3& p0, const V3& u, const V3& lo, const V3& hi, double step, int i, int j,
             std::vector<Curve>& curves) {
    double t0 = -1e300, t1 = 1e300;
    if (!detail::clipLineToBox(p0, u, lo, hi, t0, t1) || !(t1 > t0)) return;
    Curve c;
    c.at = [p0, u](double t) { return V3(p0 + t * u); };
    c.t0 = t0;
    c.t1 = t1;
    c.samples = std::max(2, static_cast<int>(std::ceil((t1 - t0) / step)) + 1);
    c.i = i;
    c.j = j;
    curves.push_back(c);
}

/// The intersection curves of primitives i and j within [lo, hi].
void pairCurves(const Primitive& a, const Primitive& b, int i, int j, const V3& lo, const V3& hi,
                double step, std::vector<Curve>& curves) {
    if (a.kind == Primitive::HalfSpace && b.kind == Primitive::HalfSpace) {
        const V3 u = a.n.cross(b.n);
        if (u.norm() < 1e-9) return;
        const V3 p0 = (a.d * b.n.cross(u) + b.d * u.cross(a.n)) / u.squaredNorm();
        addLine(p0, u.normalized(), lo, hi, step, i, j, curves);
        return;
    }
    if (a.kind == Primitive::Cylinder && b.kind == Primitive::Cylinder) return;
    const Primitive& plane = a.kind == Primitive::HalfSpace ? a : b;
    const Primitive& cyl = a.kind == Primitive::HalfSpace ? b : a;
    const double na = plane.n.dot(cyl.n);
    if (std::fabs(na) < 1e-9) {  // plane parallel to the axis: up to two lines
        const double e = plane.n.dot(cyl.c) - plane.d;
        if (std::fabs(e) >= cyl.r * (1.0 - 1e-9)) return;  // apart, or tangent (smooth)
        const V3 side = cyl.n.cross(plane.n);
        const double h = std::sqrt(cyl.r * cyl.r - e * e);
        for (double sgn : {-1.0, 1.0}) addLine(cyl.c - e * plane.n + sgn * h * side, cyl.n, lo, hi, step, i, j, curves);
        return;
    }
    const V3 e1 = cyl.n.unitOrthogonal(), e2 = cyl.n.cross(e1);
    const V3 c = cyl.c, axis = cyl.n, pn = plane.n;
    const double r = cyl.r, pd = plane.d;
    Curve curve;
    curve.at = [=](double theta) {
        const V3 q = c + r * (std::cos(theta) * e1 + std::sin(theta) * e2);
        return V3(q + ((pd - pn.dot(q)) / na) * axis);
    };
    curve.t0 = 0.0;
    curve.t1 = 2.0 * M_PI;
    curve.periodic = true;
    const double speed = r * (1.0 + std::sqrt(std::max(0.0, 1.0 - na * na)) / std::fabs(na));
    curve.samples = std::max(16, static_cast<int>(std::ceil(2.0 * M_PI * speed / step)));
    curve.i = i;
    curve.j = j;
    curves.push_back(curve);
}

/// Corners: clusters of edge ends where at least three edges end, or two meet at an angle.
std::vector<TruthCorner> findCorners(const std::vector<TruthEdge>& edges, double tolMm) {
    struct End {
        V3 p, inward;
        bool convex;
    };
    std::vector<End> ends;
    for (const TruthEdge& e : edges) {
        if (e.closed || e.pointsMm.size() < 2) continue;
        const auto& pts = e.pointsMm;
        auto v = [](const Vec3d& q) { return V3(q[0], q[1], q[2]); };
        ends.push_back({v(pts.front()), (v(pts[1]) - v(pts.front())).normalized(), e.convex});
        ends.push_back({v(pts.back()), (v(pts[pts.size() - 2]) - v(pts.back())).normalized(), e.convex});
    }
    std::vector<TruthCorner> corners;
    std::vector<std::uint8_t> used(ends.size(), 0);
    for (std::size_t a = 0; a < ends.size(); ++a) {
        if (used[a]) continue;
        std::vector<std::size_t> cluster{a};
        for (std::size_t b = a + 1; b < ends.size(); ++b)
            if (!used[b] && (ends[b].p - ends[a].p).norm() <= tolMm) cluster.push_back(b);
        for (std::size_t k : cluster) used[k] = 1;
        const bool corner = cluster.size() >= 3 ||
                            (cluster.size() == 2 && ends[cluster[0]].inward.dot(ends[cluster[1]].inward) > -0.985);
        if (!corner) continue;
        TruthCorner c;
        V3 sum = V3::Zero();
        for (std::size_t k : cluster) {
            sum += ends[k].p;
            (ends[k].convex ? c.convexEdges : c.concaveEdges) += 1;
        }
        sum /= static_cast<double>(cluster.size());
        c.positionMm = {sum.x(), sum.y(), sum.z()};
        corners.push_back(c);
    }
    return corners;
}

Vec3d toWorld(const detail::Placement& place, const Vec3d& local) {
    const V3 w = place.R * V3(local[0], local[1], local[2]) + place.t;
    return {w.x(), w.y(), w.z()};
}

}  // namespace

PhantomTruth phantomTruth(const PhantomSpec& spec) {
    validatePhantomSpec(spec);
    const PartModel model = detail::partModel(spec.part);
    const detail::Placement place = detail::placePart(spec, model);
    // Traced in the part's frame scaled to millimetres (centred, so the tests are accurate),
    // then rotated and moved into the grid.
    const Solid solid = model.solid.transformed(place.scale, Eigen::Matrix3d::Identity(), V3::Zero());
    const double s = std::min({spec.spacingMm[0], spec.spacingMm[1], spec.spacingMm[2]});
    const double step = s / 8.0;
    const V3 margin = V3::Constant(0.02 * place.scale);
    const V3 lo = place.scale * model.lo - margin, hi = place.scale * model.hi + margin;
    std::vector<Curve> curves;
    const auto& prims = solid.primitives();
    for (std::size_t i = 0; i < prims.size(); ++i)
        for (std::size_t j = i + 1; j < prims.size(); ++j)
            pairCurves(prims[i], prims[j], static_cast<int>(i), static_cast<int>(j), lo, hi, step, curves);
    const EdgeFinder finder(solid, step, place.scale);
    PhantomTruth truth;
    for (const Curve& c : curves) finder.trace(c, truth.edges);
    truth.corners = findCorners(truth.edges, 1e-4 * s);

    for (TruthEdge& e : truth.edges)
        for (Vec3d& p : e.pointsMm) p = toWorld(place, p);
    for (TruthCorner& c : truth.corners) c.positionMm = toWorld(place, c.positionMm);
    for (const PartModel::Fillet& f : model.fillets) {
        auto world = [&](const V3& p) { const V3 w = place.toWorld(p); return Vec3d{w.x(), w.y(), w.z()}; };
        truth.fillets.push_back({world(f.from), world(f.to), place.scale * f.radius});
    }
    truth.part = spec.part;
    truth.geometry = {spec.dims, spec.spacingMm, spec.originMm};
    truth.isovalue = 0.5 * (phantomAirValue(spec.type) + phantomMaterialValue(spec.type));
    truth.spec = phantomSpecJson(spec);
    return truth;
}

nlohmann::json truthToJson(const PhantomTruth& t) {
    nlohmann::json j;
    j["format"] = "sharpct-phantom-truth";
    j["version"] = 1;
    j["part"] = t.part;
    j["dims"] = {t.geometry.dims.x, t.geometry.dims.y, t.geometry.dims.z};
    j["spacing"] = t.geometry.spacingMm;
    j["origin"] = t.geometry.originMm;
    j["isovalue"] = t.isovalue;
    j["spec"] = t.spec;
    j["units"] = "mm";
    nlohmann::json edges = nlohmann::json::array();
    for (const TruthEdge& e : t.edges)
        edges.push_back({{"dihedral_deg", e.dihedralDeg}, {"convex", e.convex}, {"closed", e.closed}, {"points", e.pointsMm}});
    j["edges"] = edges;
    nlohmann::json corners = nlohmann::json::array();
    for (const TruthCorner& c : t.corners)
        corners.push_back({{"position", c.positionMm}, {"convex_edges", c.convexEdges}, {"concave_edges", c.concaveEdges}});
    j["corners"] = corners;
    nlohmann::json fillets = nlohmann::json::array();
    for (const TruthFillet& f : t.fillets)
        fillets.push_back({{"axis_from", f.axisFromMm}, {"axis_to", f.axisToMm}, {"radius", f.radiusMm}});
    j["fillets"] = fillets;
    return j;
}

PhantomTruth truthFromJson(const nlohmann::json& j, const std::string& source) {
    if (!j.is_object() || j.value("format", std::string()) != "sharpct-phantom-truth" || j.value("version", 0) != 1)
        throw FormatError(source + ": not a sharpct phantom truth (format sharpct-phantom-truth, version 1)");
    try {
        PhantomTruth t;
        t.part = j.at("part").get<std::string>();
        const auto dims = j.at("dims").get<std::vector<Index>>();
        if (dims.size() != 3) throw FormatError(source + ": dims must have three values");
        t.geometry.dims = {dims[0], dims[1], dims[2]};
        t.geometry.spacingMm = j.at("spacing").get<Vec3d>();
        t.geometry.originMm = j.at("origin").get<Vec3d>();
        for (double v : t.geometry.spacingMm)
            if (!(v > 0.0) || !std::isfinite(v)) throw FormatError(source + ": spacing must be positive");
        t.isovalue = j.at("isovalue").get<double>();
        if (j.contains("spec")) t.spec = j.at("spec");
        for (const auto& e : j.at("edges")) {
            TruthEdge edge;
            edge.dihedralDeg = e.at("dihedral_deg").get<double>();
            edge.convex = e.at("convex").get<bool>();
            edge.closed = e.at("closed").get<bool>();
            edge.pointsMm = e.at("points").get<std::vector<Vec3d>>();
            if (edge.pointsMm.empty()) throw FormatError(source + ": an edge without points");
            t.edges.push_back(std::move(edge));
        }
        for (const auto& c : j.at("corners"))
            t.corners.push_back({c.at("position").get<Vec3d>(), c.value("convex_edges", 0), c.value("concave_edges", 0)});
        if (j.contains("fillets"))
            for (const auto& f : j.at("fillets"))
                t.fillets.push_back({f.at("axis_from").get<Vec3d>(), f.at("axis_to").get<Vec3d>(), f.at("radius").get<double>()});
        return t;
    } catch (const nlohmann::json::exception& e) {
        throw FormatError(source + ": " + e.what());
    }
}

}  // namespace sharpct
