#pragma once
/// \file walls.hpp
/// The walls of a simulation (docs/architecture.md, walls): geometries with prescribed
/// motion (planes, rollers and triangle meshes, kernels/walls.hpp's kinds), as the kernels
/// see them at each step, each particle's candidate wall elements (a plane or a roller, or
/// a mesh's triangle: found through the neighbour build's cell grid, with their contacts'
/// tangential history carried over from build to build), the force (and for a mesh the
/// torque) the particles exert on each wall (summed over the sensor blocks in a fixed
/// order), each triangle's load, and the state of the meshes' servos.
#include <memory>
#include <string>
#include <vector>

#include "core/grid.hpp"
#include "core/mesh.hpp"
#include "core/particles.hpp"
#include "kernels/views.hpp"

namespace culm {

/// A plane or a finite cylinder (roller) moving with constant velocity between two times,
/// or a triangle mesh with its motion (core/mesh.hpp).
struct Geometry {
  /// The wall kind (its index in kernels::WallKinds).
  enum Kind { Plane = 0, Roller = 1, Mesh = 2 } kind = Plane;
  std::string name;
  int type = 0;                 ///< material index
  Vec3 origin;                  ///< plane point / roller centre at t = 0
  Vec3 dir{0, 0, 1};            ///< plane normal (towards the particles) / roller axis
  double radius = 0, length = 0;
  Vec3 velocity;                ///< while moving
  double move_start = 0, move_end = 1e300;
  /// A displacement before move_start (a plane or a roller): a protocol that changes the
  /// velocity at time T (core/compact.cpp's plunger) sets shift = displacement(T),
  /// move_start = T, so that the wall moves on from where it was (retarget).
  Vec3 shift;
  /// A mesh: its triangles (body frame: the world at t = 0), its motion, and the point
  /// (body frame) about which its torque is taken, which moves with it.
  std::shared_ptr<const TriangleMesh> mesh;
  MeshMotion motion;
  Vec3 reference;
  /// Displacement since t = 0 at time t (a plane or a roller).
  Vec3 displacement(double t) const;
  /// From time T on, move at velocity v (until move_end), from where the wall is at T.
  void retarget(double T, Vec3 v);
  Vec3 velocity_at(double t) const;
  /// The wall as the kernels see it at time t (a mesh's servo in state s; its triangles'
  /// place in the kernels' array is the Walls' to set).
  kernels::GeomDesc desc(double t, const ServoState& s = ServoState{}) const;
  /// Its motion and shape as f(name, member), for checkpoints (core/checkpoint.cpp; the
  /// name and material are the deck's, and checked; a mesh's triangles and motion are the
  /// deck's too, its pose follows from the time and its servo's state, which the Walls hold).
  template <class V> void visit_state(V&& visit) {
    visit("origin", origin); visit("dir", dir); visit("radius", radius); visit("length", length);
    visit("velocity", velocity); visit("move_start", move_start); visit("move_end", move_end);
  }
};

class Walls {
 public:
  /// Sized for the geometries and n particles (before the first build); the meshes'
  /// triangles to the execution space.
  void reset(const std::vector<Geometry>& geometries, Index n);
  /// The geometries as the kernels see them at time t, to the execution space.
  void upload(const std::vector<Geometry>& geometries, double t);
  /// Each particle's candidate wall elements at time t: those within the skin of its axis
  /// segment (each kind's element_candidate), through the grid's cells that each element
  /// allows, every row sorted by wall and element with its history carried over by
  /// (particle, wall, element). Valid while the particles' axis ends move less than
  /// skin/2 (the pair rule) and the walls less than skin/2: then no gap shrinks by more
  /// than the skin.
  void build_candidates(const std::vector<Geometry>& geometries, double t, const ParticleStore& P,
                        const CellGrid& grid, double skin);
  /// The largest displacement of any point of the walls at time t since the last build
  /// (a mesh's: of its bounding sphere's centre, plus its radius times the chord of its
  /// rotation).
  double moved(const std::vector<Geometry>& geometries, double t) const;
  /// The force (and torque) on each wall in the last step, from the sensor blocks' rows
  /// summed in order (it does not depend on the thread count).
  void sum_forces(Index n);
  /// After sum_forces: each servo's next speed and position (MeshMotion::servo_step).
  void servo_step(const std::vector<Geometry>& geometries, double dt);
  Vec3 force(int g) const { return force_[static_cast<std::size_t>(g)]; }
  /// The torque on a mesh about its reference point in the last step (zero for the others).
  Vec3 torque(int g) const { return torque_.empty() ? Vec3{} : torque_[static_cast<std::size_t>(g)]; }
  const ServoState& servo(int g) const { return servo_[static_cast<std::size_t>(g)]; }
  /// Each triangle of mesh g: the normal and tangential parts (magnitudes, N) of the force
  /// the particles exerted on it in the last step, its normal taken at time t.
  void triangle_loads(const std::vector<Geometry>& geometries, int g, double t, std::vector<double>& normal,
                      std::vector<double>& shear);
  /// Each particle's candidates as (wall, element), in row order (host copy, for tests).
  std::vector<std::vector<std::pair<int, int>>> candidates();
  kernels::GeomView view();
  /// Host copies of the candidates (CSR by particle: off, each candidate's wall) and their
  /// history (kernels::kWallSlots a candidate).
  void history(std::vector<Index>& off, std::vector<int>& wall, std::vector<Vec3>& shear);
  std::size_t bytes() const;
  /// Every member a checkpoint holds, as f(name, member) (core/checkpoint.cpp); the walls'
  /// descriptions are uploaded again at every step.
  /// A mesh's: each candidate's triangle, the torque rows, the triangles' loads of the last
  /// step, each mesh's pose at the last build and each servo's state; its triangles follow
  /// from the deck (load_meshes).
  template <class V> void visit_state(V&& visit) {
    visit("count", count_); visit("off", off_); visit("candidates", idx_); visit("elements", elem_);
    visit("shear", shear_); visit("block_force", block_force_); visit("block_torque", block_torque_);
    visit("load", load_); visit("force", force_); visit("torque", torque_); visit("reference", ref_);
    visit("reference_pose", ref_pose_); visit("servo", servo_);
  }
  /// The meshes' triangles to the execution space, each wall's first triangle (by reset, and
  /// for a checkpoint's walls).
  void load_meshes(const std::vector<Geometry>& geometries);

 private:
  int count_ = 0;
  bool meshes_ = false;
  Array<kernels::GeomDesc> desc_;
  Array<Index> off_;        ///< candidates, CSR by particle
  Array<int> idx_, elem_;   ///< each candidate's wall and element
  Array<Vec3> shear_, block_force_, block_torque_, load_;
  Array<kernels::MeshTriangle> tri_;   ///< the meshes' triangles, mesh after mesh
  std::vector<Index> first_;           ///< each wall's first triangle in tri_
  std::vector<Vec3> force_, torque_;
  std::vector<Vec3> ref_;        ///< each plane's and roller's displacement at the last build
  std::vector<Pose> ref_pose_;   ///< each mesh's pose at the last build
  std::vector<ServoState> servo_;
};

}  // namespace culm
