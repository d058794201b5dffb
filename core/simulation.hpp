#pragma once
/// \file simulation.hpp
/// The simulation (docs/architecture.md): the stores, the tables, the walls, the neighbour
/// lists, the sweep's scheduling and the step loop of one time step. Each part has its own
/// unit (tables.hpp, walls.hpp, neighbours.hpp, sweep_plan.hpp, bond_order.hpp); this one
/// owns them and runs the steps: when to build the lists, which kernels to call, the
/// checks between steps, the timers.
#include <functional>
#include <stdexcept>
#include <string>
#include <vector>

#include "core/neighbours.hpp"
#include "core/particles.hpp"
#include "core/sweep_plan.hpp"
#include "core/tables.hpp"
#include "core/walls.hpp"
#include "kernels/step.hpp"

namespace culm {

/// A run that went numerically wrong (exit code 3).
struct NumericalError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

enum class Integrator { Verlet, Euler };

struct Settings {
  double dt = 0;              ///< 0: dt_fraction of the smallest Rayleigh time
  double dt_fraction = 0.2;
  Vec3 gravity{0, 0, -9.81};
  double skin = 0;            ///< 0: 0.1 x smallest particle diameter
  Integrator integrator = Integrator::Verlet;
  double max_speed = 500.0;   ///< a particle faster than this stops the run (exit 3)
  bool bond_moment_feedback = true;
  double bond_damping = 0.0;
  /// Contacts also between bonded elements where they overlap (EDEM; docs/model.md 3.3),
  /// under their pair's law, computed with the bonds (the bond kernel has the pair's state at hand; the
  /// history lives with the bond, and goes to the pair when it joins the contact search).
  /// false: an intact bond is the pair's only interaction, as in Yade's cohesive contacts
  /// and LAMMPS BPM (`overlay/pair no`). Either way an intact bond's pair is kept out of the
  /// contact search, and joins it at the first neighbour build after its bond breaks, which
  /// follows at the next step.
  bool bonded_contacts = true;
  /// The bond model's other alternatives (core/tables.hpp, docs/fidelity.md).
  BondModel bond_model;
  /// With the bonded pairs' contacts on: the bonds' slots reordered at neighbour builds,
  /// those whose contact touches first (core/bond_order.hpp; BondStore::number keeps
  /// each bond's number). false: the slots keep the creation order (tests compare the two).
  bool bond_reorder = true;
  /// false: a sphere's orientation is not integrated and keeps its given value (it enters
  /// no force or torque of a sphere; LIGGGHTS and LAMMPS keep none). A sphere here has no
  /// straight part and one moment of inertia.
  bool sphere_orientation = true;
};

/// Time-step bounds that follow from materials, contact laws and bonds (docs/model.md 4).
struct TimeStepInfo {
  double rayleigh_min = 0;     ///< smallest Rayleigh time over the materials in use
  double bond_min = 1e300;     ///< smallest 2 sqrt(m*/k_n) over the bonds
  /// smallest stable period of the contact laws that bound the step themselves (the linear
  /// law's 2 sqrt(m*/k_n)) over the contact sets in use; 1e300: none
  double contact_min = 1e300;
  int rayleigh_type = -1;      ///< the material of rayleigh_min (-1: none)
  int bond_type = -1;          ///< the bond type (a T + b) of bond_min (-1: none)
  int contact_type = -1;       ///< the pair of materials (a T + b) of contact_min (-1: none)
  double stable_bound() const;
  double recommended(double fraction) const;
};

class Simulation {
 public:
  ParticleStore particles;
  BondStore bonds;
  Tables tables;
  std::vector<Geometry> geometries;
  /// What bond creation needs to know of a stalk fill (core/stalk_fill.hpp), host only and
  /// read only by create_bonds_by_contact and add_bond; empty for every other scene, which
  /// then bonds as before. bond_group[k]: the body particle k belongs to (a stalk: >= 1;
  /// 0: none); create_bonds_by_contact bonds only pairs of one group, so that stalks that
  /// touch are never bonded to one another. bond_scale[k]: the factor on the stiffnesses
  /// of particle k's bonds (the stalk's stiffness taper); a bond takes the mean of its two.
  std::vector<int> bond_group;
  std::vector<double> bond_scale;
  Settings settings;
  /// Whether a step on the host takes the pairs, bonds and the final pass in one sweep over
  /// the particles, a stretch of them a thread (kernels::sweep_steps, bitwise the three
  /// passes' results); false: the three passes (the tests compare the two).
  bool sweep = true;
  /// The sweep's stretches: 0, one a thread (the tests ask for others; the results are the
  /// same whatever the count).
  int sweep_stretches = 0;
  /// From how many particles on, where fewer than half the candidate pairs touched at the
  /// last build, the steps pass over what a large sparse packing's pairs that are apart
  /// need not do: the gather skips their zero loads (kernels::entry_apart), and the pair
  /// kernel their batches that the build's gaps and the particles' displacements since show
  /// apart (kernels::batch_apart; the starts keep the displacements, ParticleView::moved).
  /// A look an entry, a store a particle and a look a batch, which pay where the pair
  /// arrays are beyond the caches (about 35 MB at 700 bytes an element). The results are
  /// the same either way (the tests ask for 0 and compare). Set before the first step.
  Index pair_bound_from = 50000;
  /// Whether a step whose particles moved a half skin since the last neighbour build may
  /// move the build's reference points by the particles' common displacement instead of
  /// building again (shift_references; the lists and the results are the same either way,
  /// which the tests compare).
  bool shift_lists = true;

  /// Computes dt (or checks a given one against the bound: std::invalid_argument),
  /// copies to the execution space and builds the neighbour list. Call once before step().
  void initialize();
  /// Advance one time step. read_after = false promises that the caller will neither read
  /// nor change the particle state (sim.particles, kinetic_energy()) before the next
  /// step(): this step's last pass then also does the next step's first half kick and drift
  /// (one pass over the particles instead of two, results bitwise the same). time(),
  /// geometry_force(), the bonds and the pair counts stay valid.
  void step(bool read_after = true);
  /// What advance() calls after each step, with time(), geometry_force() and the bonds
  /// valid for that step (the particles not: they may be ahead): false ends the advance
  /// after that step. Called on one thread, between the steps of a go.
  using StepObserver = std::function<bool()>;
  /// Advance n time steps, as n calls of step(false) and a last one of step(read_after),
  /// with the results bitwise theirs. Where the sweep takes the steps, up to
  /// kSweepSteps of them run in one go (kernels::sweep_steps: one parallel region, one
  /// synchronisation a step), the checks between steps (neighbour lists, geometry motion,
  /// broken bonds, numerical failure) made by one thread in between; a step after which
  /// the lists must be built again ends the go, and the next one builds them. each, where
  /// given, is called after every step; where it ends the advance before the n-th step,
  /// the state is as after step(false). Returns the steps taken.
  std::int64_t advance(std::int64_t n, bool read_after = true, const StepObserver& each = {});
  /// Called by advance()'s observer: ends the advance after this step as a pause, whose
  /// steps and checks go on at the next advance() as if there had been none: the go it
  /// interrupts continues there for its remaining steps, with no check at its start that the
  /// go's own steps do not make (the bonds' order), so that a pause (a checkpoint written in
  /// it, core/checkpoint.hpp) changes no result. The state is as after step(false).
  void pause() { pause_ = true; }
  /// Whether the last advance() ended in a pause.
  bool paused() const { return paused_; }
  /// The most steps advance() takes in one go (the sweep's split is refitted between them).
  static constexpr std::int64_t kSweepSteps = 256;
  /// Steps between two looks at the bonds' order (bonds_out_of_order), with the bonded
  /// pairs' contacts on.
  static constexpr std::int64_t kBondOrderSteps = 4096;
  /// True after step(false): the particles are already half a step further (kicked, drifted).
  bool state_ahead() const { return ahead_; }
  /// Rayleigh and bond time-step bounds of the current content.
  TimeStepInfo time_step_info() const;

  /// Bonds between pairs whose surface gap is within (factor - 1)(r_i + r_j), for every
  /// pair of types with bond parameters (docs/model.md 3.5). Returns the number created.
  /// untabled, where given, receives the type pairs (a <= b) with pairs that close but no
  /// parameters. Where bond_group is set, only pairs of one group bond.
  Index create_bonds_by_contact(double factor, std::vector<std::pair<int, int>>* untabled = nullptr);
  /// One explicit bond between particles a and b (anchors at the closest axis points),
  /// its stiffnesses scaled by bond_scale where that is set.
  BondIndex add_bond(int a, int b);

  double time() const { return time_; }
  std::int64_t step_count() const { return steps_; }
  double dt() const { return dt_; }
  /// Force the particles exerted on geometry g during the last step (world frame).
  Vec3 geometry_force(int g) const { return walls_.force(g); }
  /// Torque the particles exerted on mesh g during the last step about its reference point
  /// (world frame; zero for a plane or a roller).
  Vec3 geometry_torque(int g) const { return walls_.torque(g); }
  /// The state of mesh g's servo (core/mesh.hpp) for the coming step.
  const ServoState& servo(int g) const { return walls_.servo(g); }
  /// Each triangle of mesh g: the normal and tangential parts (N) of the force on it in the
  /// last step (Walls::triangle_loads).
  void triangle_loads(int g, std::vector<double>& normal, std::vector<double>& shear) {
    walls_.triangle_loads(geometries, g, time_, normal, shear);
  }
  Index rebuilds() const { return rebuilds_; }
  /// How many times the reference points were shifted instead of a neighbour build.
  Index reference_shifts() const { return shifts_; }
  /// Wall time spent in each phase of the step since initialize (s), for the profile of
  /// `--json`: a few clock reads per step, next to microseconds to milliseconds of work.
  /// A sweep (one thread) is timed as a whole: sweep holds it, and pairs, bonds and finish
  /// stay 0 in the steps it takes.
  struct PhaseTimes { double integrate = 0, neighbours = 0, pairs = 0, bonds = 0, finish = 0, sweep = 0; };
  const PhaseTimes& phase_times() const { return phase_; }
  /// The current split among the threads of the pair, bond and finish loops (shares of
  /// each loop's range; empty below 2 threads or before a loop ran in parallel).
  /// sweep: each stretch's share of the particles (the sweep's split; empty with one).
  struct Split { std::vector<double> pairs, bonds, finish, sweep; };
  Split thread_split() const;
  Index candidate_pairs() const { return pairs_.size(); }
  /// Pairs in contact at the last step.
  Index touching_pairs();
  /// Kinetic energy (translational + rotational), deterministic sum.
  double kinetic_energy();
  /// Bytes held by stores, lists, history and buffers.
  std::size_t bytes() const;
  /// Rebuild the candidate list now (tests); keeps history by pair.
  void rebuild_neighbours();
  /// Whether the bonds' slots are kept in order (order_bonds): the bonded pairs' contacts
  /// on and derived, `bond_reorder`, two bonds or more.
  bool orders_bonds() const;
  /// At a neighbour build where orders_bonds(): the bonds in order (culm::order_bonds).
  void order_bonds();
  /// Whether their order has drifted enough to build again (culm::bonds_out_of_order).
  bool bonds_out_of_order();
  /// Each particle's wall candidates as (geometry, element), in row order (host copy, for
  /// tests).
  std::vector<std::vector<std::pair<int, int>>> wall_candidates() { return walls_.candidates(); }
  /// Candidate pairs as (i, j), i < j (host copy, for tests).
  std::vector<std::pair<int, int>> candidate_list();
  /// The contacts' tangential history (host copies, for the compliance budget of
  /// core/budget.hpp): each candidate pair's (i, j) with its history, and each particle's
  /// wall candidates (CSR: wall_off, wall) with theirs (kernels::kWallSlots a candidate).
  void contact_history(std::vector<std::pair<int, int>>& pairs, std::vector<Vec3>& pair_shear,
                       std::vector<Index>& wall_off, std::vector<int>& wall, std::vector<Vec3>& wall_shear) {
    pairs_.history(pairs, pair_shear);
    walls_.history(wall_off, wall, wall_shear);
  }
  /// Verlet skin in use (m).
  double skin() const { return skin_; }
  /// The contact set every candidate pair takes (Tables::idx; all particles of one type in
  /// one world), read without a lookup per pair; -1: none (tests).
  Index uniform_contact_set() const { return uniform_set_; }
  /// The contact parameters as the kernels see them (after initialize).
  kernels::TableView table_view();
  /// The bond kernel's options from the settings (the bonded pairs' contacts with the
  /// parameters tab; after initialize).
  kernels::BondOptions bond_options(const kernels::TableView& tab) const;

  /// Every member of the state between two steps that later steps depend on, as
  /// f(name, member), for checkpoints (core/checkpoint.cpp): the stores, the candidate
  /// pairs, the load lists, the half-skin references, the walls' candidates, the geometries'
  /// motion, the step counter, time and dt, the flags between steps. Not visited: what the
  /// deck gives (tables, settings) and what changes no result (the sweep's plan, the threads'
  /// balance, the timers).
  template <class V> void visit_state(V&& visit) {
    const auto in = [&visit](std::string unit) {
      return [&visit, unit](const char* name, auto& member) { visit(unit + "/" + name, member); };
    };
    particles.visit_state(in("particles"));
    bonds.visit_state(in("bonds"));
    pairs_.visit_state(in("pairs"));
    loads_.visit_state(in("loads"));
    refs_.visit_state(in("references"));
    walls_.visit_state(in("walls"));
    for (std::size_t g = 0; g < geometries.size(); ++g)
      geometries[g].visit_state(in("geometries/" + std::to_string(g)));
    visit("steps", steps_); visit("time", time_); visit("dt", dt_); visit("skin", skin_);
    visit("rebuilds", rebuilds_); visit("shifts", shifts_); visit("order_check_at", order_check_at_);
    visit("rebuild_due", rebuild_due_); visit("handover_due", handover_due_); visit("ahead", ahead_);
    visit("ahead_maxd2", ahead_maxd2_); visit("go_left", go_left_); visit("uniform_set", uniform_set_);
    visit("bad_blocks", bad_blk_);
  }
  /// Instead of initialize(), on a simulation built from the same deck whose visit_state
  /// members a checkpoint's were read into: what initialize() derives from the deck besides
  /// (the contact table), with no neighbour build and no step.
  void resume();


 private:
  /// Up to n steps of advance(): those of one go, or one step off the sweep; returns how
  /// many (stopped: each ended them).
  std::int64_t advance_some(std::int64_t n, bool read_after, const StepObserver& each, bool& stopped);
  /// Whether the next step's start builds the lists whatever the particles did: a bond broke
  /// (rebuild_due_), or the geometries' displacement `moved` and the references' shift
  /// leave the geometry candidates no room.
  bool build_forced(double moved) const;
  /// After a step in which a bond broke: its pair joins the contact search at the next step.
  void bond_broke();
  /// Throws the NumericalError of the step just taken (a particle went wrong in it).
  [[noreturn]] void numerical_failure();
  /// After a step: the walls' forces summed, the servos moved on (Walls::servo_step).
  void walls_sensed();
  /// The walls' largest displacement at time t since the last build (0 without walls).
  double walls_moved(double t) const;
  /// Shifts the lists' reference points instead of a build where that keeps them valid
  /// (SkinReferences::shift); whether it did.
  bool shift_references(double geometry_moved);
  /// The contact parameters of every set as the kernels see them, to the execution space.
  void upload_contact_table();

  double dt_ = 0, time_ = 0, skin_ = 0;
  std::int64_t steps_ = 0;
  bool initialized_ = false;
  Index rebuilds_ = 0, shifts_ = 0;
  std::int64_t order_check_at_ = 0;   ///< the step at which to look at the bonds' order next
  bool rebuild_due_ = false;    ///< a bond broke: its pair joins the contact search
  bool handover_due_ = false;   ///< a bond broke with its contact on: its history goes to the pair at the build
  bool ahead_ = false;          ///< the next step's start is done (step(false))
  double ahead_maxd2_ = 0;      ///< its largest squared displacement since the last build
  std::int64_t go_left_ = 0;    ///< steps left of the go a pause interrupted (0: none)
  bool pause_ = false, paused_ = false;   ///< pause() called in this advance; the last one paused
  PhaseTimes phase_;
  /// Each loop's split among the threads (integrate, pairs, bonds, finish), refitted to
  /// the threads' times at every step.
  backend::Balance balance_[4];
  CandidateList pairs_;
  LoadList loads_;
  SkinReferences refs_;
  SweepScheduler sweep_plan_;
  Walls walls_;
  Array<Index> bad_blk_;        ///< per sensor block: 1 + the last particle that went wrong
  Array<kernels::ContactParams> contact_table_;
  Index uniform_set_ = -1;   ///< the contact set all pairs share (kernels::TableView::uniform), -1: none
  bool first_law_ = false;   ///< every contact set takes the registry's first law (kernels::TableView::first_law)
};

}  // namespace culm
