#pragma once
/// \file math.hpp
/// Small vector math usable inside kernels on every backend: Vec3, Quat, and the
/// functions kernels need, mapped onto Kokkos:: or std:: as the backend requires.
#include <cmath>
#include "backends/backend.hpp"
#include "backends/pack.hpp"

namespace culm::math {

#if CULM_BACKEND_ID == CULM_BACKEND_KOKKOS
// Kokkos 3.x keeps its math functions in Kokkos::Experimental (Kokkos 4 in Kokkos::).
#if KOKKOS_VERSION < 40000
using Kokkos::Experimental::sqrt; using Kokkos::Experimental::fabs; using Kokkos::Experimental::log;
using Kokkos::Experimental::pow; using Kokkos::Experimental::sin; using Kokkos::Experimental::cos;
using Kokkos::Experimental::exp;
#else
using Kokkos::sqrt; using Kokkos::fabs; using Kokkos::log; using Kokkos::pow;
using Kokkos::sin; using Kokkos::cos; using Kokkos::exp;
#endif
#else
using std::sqrt; using std::fabs; using std::log; using std::pow;
using std::sin; using std::cos; using std::exp;
#endif

constexpr double pi = 3.14159265358979323846;

template <class T> CULM_INLINE T min(T a, T b) { return a < b ? a : b; }
template <class T> CULM_INLINE T max(T a, T b) { return a > b ? a : b; }
template <class T> CULM_INLINE T clamp(T v, T lo, T hi) { return v < lo ? lo : (v > hi ? hi : v); }

/// A 3-vector over a real type R: double, or Pack<W> for W vectors at once (pack.hpp).
template <class R>
struct Vec3T {
  R x = R(0), y = R(0), z = R(0);
  CULM_INLINE R& operator[](int d) { return d == 0 ? x : (d == 1 ? y : z); }
  CULM_INLINE R operator[](int d) const { return d == 0 ? x : (d == 1 ? y : z); }
};
using Vec3 = Vec3T<double>;
/// R without deduction: a scalar factor converts to the vector's real type (2 * v, 0.5 * packs).
template <class R> struct SameReal { using type = R; };
template <class R> using Scalar = typename SameReal<R>::type;

template <class R> CULM_INLINE Vec3T<R> operator+(Vec3T<R> a, Vec3T<R> b) { return {a.x + b.x, a.y + b.y, a.z + b.z}; }
template <class R> CULM_INLINE Vec3T<R> operator-(Vec3T<R> a, Vec3T<R> b) { return {a.x - b.x, a.y - b.y, a.z - b.z}; }
template <class R> CULM_INLINE Vec3T<R> operator-(Vec3T<R> a) { return {-a.x, -a.y, -a.z}; }
template <class R> CULM_INLINE Vec3T<R> operator*(Scalar<R> s, Vec3T<R> a) { return {s * a.x, s * a.y, s * a.z}; }
template <class R> CULM_INLINE Vec3T<R> operator*(Vec3T<R> a, Scalar<R> s) { return {s * a.x, s * a.y, s * a.z}; }
/// One division and three products (a division costs several products).
template <class R> CULM_INLINE Vec3T<R> operator/(Vec3T<R> a, Scalar<R> s) {
  const R r = R(1.0) / s;
  return {a.x * r, a.y * r, a.z * r};
}
template <class R> CULM_INLINE Vec3T<R>& operator+=(Vec3T<R>& a, Vec3T<R> b) { a.x += b.x; a.y += b.y; a.z += b.z; return a; }
template <class R> CULM_INLINE Vec3T<R>& operator-=(Vec3T<R>& a, Vec3T<R> b) { a.x -= b.x; a.y -= b.y; a.z -= b.z; return a; }
template <class R> CULM_INLINE Vec3T<R>& operator*=(Vec3T<R>& a, Scalar<R> s) { a.x *= s; a.y *= s; a.z *= s; return a; }
template <class R> CULM_INLINE R dot(Vec3T<R> a, Vec3T<R> b) { return a.x * b.x + a.y * b.y + a.z * b.z; }
template <class R> CULM_INLINE Vec3T<R> cross(Vec3T<R> a, Vec3T<R> b) {
  return {a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x};
}
template <class R> CULM_INLINE R norm2(Vec3T<R> a) { return dot(a, a); }
template <class R> CULM_INLINE R norm(Vec3T<R> a) { return sqrt(dot(a, a)); }
/// c ? a : b, lane by lane for packs.
template <class M, class R> CULM_INLINE Vec3T<R> select(M c, Vec3T<R> a, Vec3T<R> b) {
  return {select(c, a.x, b.x), select(c, a.y, b.y), select(c, a.z, b.z)};
}
/// Unit vector of a; the zero vector stays zero.
CULM_INLINE Vec3 unit(Vec3 a) {
  const double l = norm(a);
  return l > 0 ? a / l : Vec3{0, 0, 0};
}
/// Some unit vector perpendicular to a (a != 0).
CULM_INLINE Vec3 any_perpendicular(Vec3 a) {
  const Vec3 t = fabs(a.x) < 0.9 * norm(a) ? Vec3{1, 0, 0} : Vec3{0, 1, 0};
  return unit(cross(a, t));
}

/// Unit quaternion (w, x, y, z) rotating body to world, over a real type R as Vec3T.
template <class R>
struct QuatT {
  R w = R(1), x = R(0), y = R(0), z = R(0);
};
using Quat = QuatT<double>;
template <class R> CULM_INLINE QuatT<R> operator*(QuatT<R> a, QuatT<R> b) {
  return {a.w * b.w - a.x * b.x - a.y * b.y - a.z * b.z,
          a.w * b.x + a.x * b.w + a.y * b.z - a.z * b.y,
          a.w * b.y - a.x * b.z + a.y * b.w + a.z * b.x,
          a.w * b.z + a.x * b.y - a.y * b.x + a.z * b.w};
}
/// (0, v) q: the product with a pure quaternion, without the terms of its zero real part
/// (the same operations as the full product otherwise, in the same order).
template <class R> CULM_INLINE QuatT<R> pure_times(Vec3T<R> v, QuatT<R> b) {
  return {-(v.x * b.x) - v.y * b.y - v.z * b.z,
          v.x * b.w + v.y * b.z - v.z * b.y,
          -(v.x * b.z) + v.y * b.w + v.z * b.x,
          v.x * b.y - v.y * b.x + v.z * b.w};
}
/// c ? a : b, lane by lane for packs.
template <class M, class R> CULM_INLINE QuatT<R> select(M c, QuatT<R> a, QuatT<R> b) {
  return {select(c, a.w, b.w), select(c, a.x, b.x), select(c, a.y, b.y), select(c, a.z, b.z)};
}
CULM_INLINE Quat normalized(Quat q) {
  const double r = 1.0 / sqrt(q.w * q.w + q.x * q.x + q.y * q.y + q.z * q.z);
  return {q.w * r, q.x * r, q.y * r, q.z * r};
}
/// q / |q| for a q that a small rotation step moved off the unit sphere: for |q|^2 = 1 + e
/// with |e| < 1e-5, 1/sqrt(1 + e) = 1 - e/2 + 3 e^2/8 to within 5 |e|^3 / 16 < 3.2e-16
/// (round-off), without the root and the division; otherwise exactly (the root only where
/// some lane needs it). The squares summed in pairs and the series as (1 - e/2) + (3e/8) e:
/// fewer additions one after another (the Richardson step chains four of these).
template <class R> CULM_INLINE QuatT<R> normalized_near_unit(QuatT<R> q) {
  const R e = (q.w * q.w + q.x * q.x) + (q.y * q.y + q.z * q.z) - 1.0;
  const auto near = fabs(e) < R(1e-5);
  R r = (1.0 - 0.5 * e) + (0.375 * e) * e;
  if (any(!near)) r = select(near, r, R(1.0) / sqrt(R(1.0) + e));
  return {q.w * r, q.x * r, q.y * r, q.z * r};
}
/// world = R(q) body
template <class R> CULM_INLINE Vec3T<R> rotate(QuatT<R> q, Vec3T<R> v) {
  const Vec3T<R> u{q.x, q.y, q.z};
  const Vec3T<R> t = 2.0 * cross(u, v);
  return v + q.w * t + cross(u, t);
}
/// R(q) e_z, the body z axis in the world frame: the third column of the rotation matrix.
template <class R> CULM_INLINE Vec3T<R> axis_z(QuatT<R> q) {
  return {2.0 * (q.x * q.z + q.w * q.y), 2.0 * (q.y * q.z - q.w * q.x), 1.0 - 2.0 * (q.x * q.x + q.y * q.y)};
}
/// body = R(q)^T world
template <class R> CULM_INLINE Vec3T<R> rotate_inv(QuatT<R> q, Vec3T<R> v) {
  return rotate(QuatT<R>{q.w, -q.x, -q.y, -q.z}, v);
}
/// Quaternion of a rotation by |axis_angle| about axis_angle.
CULM_INLINE Quat from_rotation_vector(Vec3 r) {
  const double a = norm(r);
  if (a < 1e-300) return Quat{1, 0, 0, 0};
  const double s = sin(0.5 * a) / a;
  return Quat{cos(0.5 * a), s * r.x, s * r.y, s * r.z};
}
/// Quaternion turning unit vector a onto unit vector b (shortest arc).
CULM_INLINE Quat from_two_vectors(Vec3 a, Vec3 b) {
  a = unit(a); b = unit(b);
  const double c = dot(a, b);
  if (c < -1.0 + 1e-14) {
    const Vec3 p = any_perpendicular(a);
    return Quat{0, p.x, p.y, p.z};
  }
  const Vec3 ax = cross(a, b);
  return normalized(Quat{1.0 + c, ax.x, ax.y, ax.z});
}

}  // namespace culm::math
