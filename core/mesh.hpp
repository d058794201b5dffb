#pragma once
/// \file mesh.hpp
/// Triangle meshes as walls (docs/meshes.md): reading STL files (binary and ASCII) with
/// every defect a clear error, placing them (scale, rotation, translation), and their
/// motion: segments of constant velocity and angular velocity, a sinusoidal vibration, a
/// table of displacement and angle against time, or a servo that moves the mesh along an
/// axis until the particles push back with a target force.
#include <array>
#include <memory>
#include <string>
#include <vector>

#include "backends/math.hpp"
#include "kernels/views.hpp"

namespace culm {
using math::Quat;
using math::Vec3;

/// A mesh's triangles, welded: the vertices of the file that are equal (bit for bit) are
/// one vertex. Coordinates in the mesh's body frame: the world frame at t = 0, after the
/// deck's scale, rotation and translation.
struct TriangleMesh {
  std::string file;                          ///< the file as the deck names it (for messages)
  std::vector<Vec3> vertices;
  std::vector<std::array<int, 3>> triangles;  ///< vertex indices, counter-clockwise about the normal
  Vec3 centroid;                             ///< of its surface (area-weighted)
  Vec3 centre;                               ///< of its bounding box
  double radius = 0;                         ///< every vertex lies within radius of centre
  std::size_t size() const { return triangles.size(); }
  /// Triangle k as the kernels see it (kernels::MeshTriangle).
  kernels::MeshTriangle kernel_triangle(std::size_t k) const;
  Vec3 normal(std::size_t k) const;
  double area(std::size_t k) const;
};

/// A mesh of these vertices and triangles (its centroid, bounding box and sphere derived;
/// the triangles are not checked).
TriangleMesh make_mesh(std::vector<Vec3> vertices, std::vector<std::array<int, 3>> triangles, const std::string& file);

/// Reads an STL file, binary or ASCII (binary where its size is 84 + 50 n bytes for the n
/// its header gives), scales it by `scale`, rotates it by q and translates it by t. Every
/// defect throws a DeckError naming the file and, where it applies, the line (ASCII) and
/// the triangle (1-based, in the file's order): a file that cannot be read, is empty, is no
/// STL, holds no triangle, a coordinate that is not finite, a degenerate triangle (its
/// area below 1e-12 of its longest edge squared: collinear or repeated vertices).
TriangleMesh read_stl(const std::string& path, const std::string& shown, double scale, Quat q, Vec3 t);

/// A rigid placement: world = R(q) body + s.
struct Pose {
  Quat q;
  Vec3 s;
  Vec3 apply(Vec3 b) const { return math::rotate(q, b) + s; }
};

/// One segment of prescribed motion: from start to end the mesh moves as a rigid body
/// whose point `origin` (world, at start) moves with `velocity`, turning at
/// `angular_velocity` about it.
struct MotionSegment {
  double start = 0, end = 1e300;
  Vec3 velocity, angular_velocity, origin;
  Pose at_start;   ///< the pose at start (the segments before it applied)
};

/// A sinusoidal displacement amplitude sin(2 pi frequency (t - start)) along axis, from
/// start to end (a whole number of half periods, so that it ends at rest where it began).
struct Vibration {
  double amplitude = 0, frequency = 0, start = 0, end = 1e300;
  Vec3 axis;
};

/// A table of time against displacement and angle about an axis through origin (a CSV
/// file of rows time, dx, dy, dz, angle: s, m, rad), interpolated linearly; before its first
/// row and after its last the mesh rests at that row's placement.
struct MotionTable {
  std::string file;
  std::vector<double> time, angle;
  std::vector<Vec3> displacement;
  Vec3 axis, origin;
};

/// A servo (after LIGGGHTS' mesh/surface/stress/servo): the mesh moves along `axis` at a
/// speed of max_speed times clamp(kp e + ki int e dt + kd de/dt, -1, 1), with e the error
/// of the force the particles push back with, relative to the target:
/// e = (target - F_back) / target, F_back = -(force on the mesh) . axis. The integral is
/// not accumulated while the speed is saturated (anti-windup).
struct ServoSpec {
  Vec3 axis;           ///< unit
  double target = 0;   ///< N (a pressure times its area)
  double max_speed = 0;
  double kp = 1, ki = 0, kd = 0;
};

/// What a servo carries from step to step.
struct ServoState {
  double position = 0;   ///< its displacement along the axis (m)
  double speed = 0;      ///< along the axis, in the coming step (m/s)
  double integral = 0;   ///< of the relative error (s)
  double error = 0;      ///< the last relative error
  double force = 0;      ///< the last force the particles pushed back with (N)
  double started = 0;    ///< 1 once an error was measured (the derivative term needs two);
                         ///< a double, as the rest: a checkpoint holds the state as doubles
};

/// A mesh's motion: segments (with an optional vibration on top), a table, or a servo.
struct MeshMotion {
  std::vector<MotionSegment> segments;
  bool vibrates = false;
  Vibration vibration;
  bool tabled = false;
  MotionTable table;
  bool servo = false;
  ServoSpec servo_spec;

  /// Whether the mesh ever leaves its placement at t = 0.
  bool moves() const { return !segments.empty() || vibrates || tabled || servo; }
  /// The segments' start poses (after the segments are set).
  void prepare();
  /// From time t on (t >= the running segment's start), the translation velocity v: the
  /// running segment ends at t and one with v begins there from the pose reached, appended,
  /// or with `in_place` in the running segment's place. A controller that sets the speed
  /// every step (the compaction's servo) keeps one segment in place instead of one a step,
  /// each call O(1); the path up to t is the same either way.
  void steer(double t, Vec3 v, bool in_place);
  /// The pose at time t, and the velocity of the world point `at` and the angular velocity
  /// then. A servo's from its state.
  Pose pose(double t, const ServoState& s) const;
  void velocity(double t, const ServoState& s, Vec3 at, Vec3& v, Vec3& w) const;
  /// One step of the servo: the force on the mesh in the step just taken, the step dt.
  void servo_step(ServoState& s, Vec3 force, double dt) const;
};

/// Reads a motion table (see MotionTable) from a CSV file; errors throw a DeckError naming
/// the file and the line.
void read_motion_table(const std::string& path, const std::string& shown, MotionTable& t);

}  // namespace culm
