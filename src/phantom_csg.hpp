// Constructive solid geometry for the CT phantoms (phantom.hpp): solids built from half-spaces
// and infinite cylinders by union, intersection and difference, with exact signed distances
// of the primitives. Private to src/: the phantom generator and its ground truth use it.
#pragma once

#include "sharpct/grid.hpp"
#include "sharpct/phantom.hpp"

#include <Eigen/Core>

#include <cstdint>
#include <string>
#include <vector>

namespace sharpct::detail {

using V3 = Eigen::Vector3d;

/// A primitive solid: the half-space {n.p <= d} or the infinite solid cylinder of radius r
/// around the line c + t a. Both have exact signed distances (negative inside).
struct Primitive {
    enum Kind : std::uint8_t { HalfSpace, Cylinder };
    Kind kind = HalfSpace;
    V3 n = V3::UnitZ();  ///< half-space: unit outward normal; cylinder: unit axis
    double d = 0.0;      ///< half-space offset
    V3 c = V3::Zero();   ///< cylinder: a point of the axis
    double r = 0.0;      ///< cylinder radius

    double distance(const V3& p) const;
    /// Outward unit normal of the primitive's own surface at (or nearest to) p.
    V3 normal(const V3& p) const;
};

/// A CSG tree. Leaves refer to primitives; a node's value at p is the min (union), max
/// (intersection) or max(a, -b) (difference) of its children's. The value is zero on the
/// solid's surface, negative inside, and never larger in magnitude than the true distance.
class Solid {
public:
    enum Op : std::uint8_t { Leaf, Union, Intersection, Difference };

    int halfSpace(const V3& outwardNormal, double offset);  ///< {n.p <= offset}, n normalised
    int cylinder(const V3& point, const V3& axis, double radius);
    /// An axis-aligned box [lo, hi] as the intersection of six half-spaces.
    int box(const V3& lo, const V3& hi);
    int unite(int a, int b);
    int intersect(int a, int b);
    int subtract(int a, int b);
    void setRoot(int node) { mRoot = node; }

    /// Signed (bounding) distance at p.
    double value(const V3& p) const { return valueOf(mRoot, p); }
    bool inside(const V3& p) const { return value(p) < 0.0; }
    /// Inside or not, with each primitive's membership given (in[i] for primitive i).
    bool insideGiven(const std::vector<std::uint8_t>& in) const { return boolOf(mRoot, in); }

    const std::vector<Primitive>& primitives() const { return mPrimitives; }
    /// The same solid scaled by s, rotated by R and moved by t: p -> R (s p) + t.
    Solid transformed(double s, const Eigen::Matrix3d& R, const V3& t) const;

private:
    struct Node {
        Op op = Leaf;
        int a = -1, b = -1;  ///< children, or (leaf) a = primitive index
    };
    int add(Node n);
    double valueOf(int node, const V3& p) const;
    bool boolOf(int node, const std::vector<std::uint8_t>& in) const;

    std::vector<Primitive> mPrimitives;
    std::vector<Node> mNodes;
    int mRoot = -1;
};

/// A part in its local frame (units of about its size, centred on the origin): the solid, a
/// box that holds it, and its fillets (axis segment and radius).
struct PartModel {
    struct Fillet {
        V3 from, to;
        double radius = 0.0;
    };
    Solid solid;
    V3 lo, hi;
    std::vector<Fillet> fillets;
    /// Radius of the part's bounding sphere about the origin.
    double radius() const { return hi.cwiseAbs().cwiseMax(lo.cwiseAbs()).norm(); }
};

/// The part called `name` (phantomPartNames()); throws ValueError for another name.
PartModel partModel(const std::string& name);

/// Where a spec puts its part: local point p goes to R (scale p) + t, world millimetres.
struct Placement {
    double scale = 1.0;
    Eigen::Matrix3d R = Eigen::Matrix3d::Identity();
    V3 t = V3::Zero();
    V3 toWorld(const V3& p) const { return R * (scale * p) + t; }
};
/// The placement of spec.part; also the bound its scaled bounding sphere must keep from the
/// grid's faces (PhantomSpec::fill). The scale is <= 0 when the grid is too small.
Placement placePart(const PhantomSpec& spec, const PartModel& model);

/// Fraction of the axis-aligned box [0, size] inside the half-space {n.x <= d} (n any
/// direction, not necessarily unit): exact, by inclusion-exclusion over the box's vertices.
double boxHalfSpaceFraction(const V3& size, const V3& n, double d);

}  // namespace sharpct::detail
