#include "phantom_csg.hpp"

#include <Eigen/Geometry>

#include <algorithm>
#include <cmath>

namespace sharpct::detail {

double Primitive::distance(const V3& p) const {
    if (kind == HalfSpace) return n.dot(p) - d;
    const V3 q = p - c;
    return (q - q.dot(n) * n).norm() - r;
}

V3 Primitive::normal(const V3& p) const {
    if (kind == HalfSpace) return n;
    const V3 q = p - c;
    const V3 radial = q - q.dot(n) * n;
    const double len = radial.norm();
    if (len == 0.0) return n.unitOrthogonal();
    return radial / len;
}

int Solid::add(Node n) {
    mNodes.push_back(n);
    mRoot = static_cast<int>(mNodes.size()) - 1;
    return mRoot;
}

int Solid::halfSpace(const V3& outwardNormal, double offset) {
    Primitive p;
    p.kind = Primitive::HalfSpace;
    const double len = outwardNormal.norm();
    p.n = outwardNormal / len;
    p.d = offset / len;
    mPrimitives.push_back(p);
    return add({Leaf, static_cast<int>(mPrimitives.size()) - 1, -1});
}

int Solid::cylinder(const V3& point, const V3& axis, double radius) {
    Primitive p;
    p.kind = Primitive::Cylinder;
    p.n = axis.normalized();
    p.c = point;
    p.r = radius;
    mPrimitives.push_back(p);
    return add({Leaf, static_cast<int>(mPrimitives.size()) - 1, -1});
}

int Solid::box(const V3& lo, const V3& hi) {
    int node = -1;
    for (int d = 0; d < 3; ++d) {
        const int upper = halfSpace(V3::Unit(d), hi[d]);
        const int lower = halfSpace(-V3::Unit(d), -lo[d]);
        const int slab = intersect(upper, lower);
        node = node < 0 ? slab : intersect(node, slab);
    }
    return node;
}

int Solid::unite(int a, int b) { return add({Union, a, b}); }
int Solid::intersect(int a, int b) { return add({Intersection, a, b}); }
int Solid::subtract(int a, int b) { return add({Difference, a, b}); }

double Solid::valueOf(int node, const V3& p) const {
    const Node& n = mNodes[static_cast<std::size_t>(node)];
    switch (n.op) {
        case Leaf: return mPrimitives[static_cast<std::size_t>(n.a)].distance(p);
        case Union: return std::min(valueOf(n.a, p), valueOf(n.b, p));
        case Intersection: return std::max(valueOf(n.a, p), valueOf(n.b, p));
        case Difference: return std::max(valueOf(n.a, p), -valueOf(n.b, p));
    }
    return 0.0;
}

bool Solid::boolOf(int node, const std::vector<std::uint8_t>& in) const {
    const Node& n = mNodes[static_cast<std::size_t>(node)];
    switch (n.op) {
        case Leaf: return in[static_cast<std::size_t>(n.a)] != 0;
        case Union: return boolOf(n.a, in) || boolOf(n.b, in);
        case Intersection: return boolOf(n.a, in) && boolOf(n.b, in);
        case Difference: return boolOf(n.a, in) && !boolOf(n.b, in);
    }
    return false;
}

Solid Solid::transformed(double s, const Eigen::Matrix3d& R, const V3& t) const {
    Solid out = *this;
    for (Primitive& p : out.mPrimitives) {
        if (p.kind == Primitive::HalfSpace) {
            p.n = R * p.n;
            p.d = s * p.d + p.n.dot(t);
        } else {
            p.c = R * (s * p.c) + t;
            p.n = R * p.n;
            p.r *= s;
        }
    }
    return out;
}

namespace {

// k! * prod(u) * fraction of the unit box under sum_i u_i y_i <= d, for the k extents u
// (inclusion-exclusion over the box's vertices; every u_i > 0).
double simplexSum(const double* u, int k, double d) {
    double sum = 0.0;
    for (int mask = 0; mask < (1 << k); ++mask) {
        double t = d;
        int sign = 1;
        for (int i = 0; i < k; ++i)
            if (mask & (1 << i)) {
                t -= u[i];
                sign = -sign;
            }
        if (t > 0.0) sum += sign * std::pow(t, k);
    }
    return sum;
}

}  // namespace

double boxHalfSpaceFraction(const V3& size, const V3& n, double d) {
    // Flip axes so that every component of n is >= 0; then the plane's offset over the box
    // ranges from 0 to the sum of the extents u_i = n_i size_i.
    double u[3];
    for (int i = 0; i < 3; ++i) {
        double ni = n[i];
        if (ni < 0.0) {
            d -= ni * size[i];
            ni = -ni;
        }
        u[i] = ni * size[i];
    }
    const double total = u[0] + u[1] + u[2];
    if (d <= 0.0) return 0.0;
    if (d >= total) return 1.0;
    // The smaller side is the more accurate one.
    const bool complement = d > 0.5 * total;
    if (complement) d = total - d;
    // An extent below 1e-4 of the largest would cost precision in the inclusion-exclusion
    // (it divides by the product of the extents): take the plane at its mean over that axis,
    // an error of second order in the extent.
    const double largest = std::max({u[0], u[1], u[2]});
    double kept[3];
    int k = 0;
    for (double ui : u) {
        if (ui >= 1e-4 * largest) kept[k++] = ui;
        else d -= 0.5 * ui;
    }
    double fraction = 0.0;
    if (d > 0.0) {
        double denominator = 1.0;
        for (int i = 0; i < k; ++i) denominator *= kept[i] * (i + 1);
        fraction = std::clamp(simplexSum(kept, k, d) / denominator, 0.0, 1.0);
    }
    return complement ? 1.0 - fraction : fraction;
}

}  // namespace sharpct::detail
