#pragma once
/// \file neighbours.hpp
/// The neighbour lists of docs/architecture.md (one time step, step 2): the candidate pairs
/// of the contact search (a half list, rows by first particle, found through the cell grid,
/// an intact bond's pair left out), the pairs' tangential history carried over by pair
/// identity from build to build, each particle's load entries in the order it gathers them,
/// and the reference points of the half-skin rule that decides when to build again.
#include <utility>
#include <vector>

#include "core/grid.hpp"
#include "core/particles.hpp"
#include "kernels/views.hpp"

namespace culm {

/// Pairs kept out of the contact search: CSR by the first element i of the partners j > i,
/// each row sorted (empty: none).
struct PairExclusion {
  std::vector<Index> off;
  std::vector<int> j;
  bool has(Index i, int jj) const {
    if (off.empty()) return false;
    for (Index e = off[i]; e < off[i + 1]; ++e)
      if (j[e] >= jj) return j[e] == jj;
    return false;
  }
  /// The pairs of the intact bonds of B among n particles.
  static PairExclusion intact_bonds(BondStore& B, Index n);
};

/// Cell-list candidate search on host data: rows (CSR by i) of j > i in the same world
/// whose axis segments are closer than r_i + r_j + `extra`, and not excluded, each row
/// sorted by j. Cells are sized by the bounding spheres (CellGrid), so no pair can be
/// missed. The grid's search distance must be at least `extra`.
void find_candidates(const ParticleStore& P, const CellGrid& grid, double extra, std::vector<Index>& off,
                     std::vector<int>& nbr, const PairExclusion& excluded = PairExclusion{});
/// The same with a grid of its own.
void find_candidates(const ParticleStore& P, double extra, std::vector<Index>& off, std::vector<int>& nbr,
                     const PairExclusion& excluded = PairExclusion{});

/// Each particle's load entries in the order the gather sums them (kernels::IncidenceView):
/// its pairs as first (row i of the half list: pair_off, n + 1 offsets), its pairs as
/// second (pair_j: the second particle of each row entry), both in row order, then its
/// bonds (bond_i, bond_j of nbonds bonds) in bond order. A pair entry points at the pair's
/// slot in the pair arrays: pair_slot[e] for row entry e (null: e). off: n + 1 offsets
/// into load.
void build_load_list(Index n, const std::vector<Index>& pair_off, const std::vector<int>& pair_j, Index nbonds,
                     const int* bond_i, const int* bond_j, std::vector<Index>& off,
                     std::vector<kernels::LoadEntry>& load, const int* pair_slot = nullptr);

/// What a neighbour build found, on the host: the rows (CSR by first particle, each sorted
/// by second), each row entry's slot in the pair arrays, and each slot's two particles.
struct CandidateRows {
  std::vector<Index> off;
  std::vector<int> nbr, slot, si, sj;
  /// The pairs whose bodies touch at the build (capsules: pair_slots finds them; -1: not
  /// looked at).
  Index touching = -1;
  /// Each slot's surface gap at the build, less a margin, rounded down (kernels::PairView::gap;
  /// capsules only, else empty).
  std::vector<float> gap;
  Index size() const { return static_cast<Index>(nbr.size()); }
};

/// The candidate pairs in slot order with their history and load buffers (kernels::PairView).
class CandidateList {
 public:
  /// The candidates of a build: the rows within `skin`, not excluded, through grid, and
  /// their slots (with `partition`, each sensor block's pairs that touch now first: see
  /// pair_slots in neighbours.cpp).
  static CandidateRows find(const ParticleStore& P, const CellGrid& grid, double skin, const PairExclusion& excluded,
                            bool partition);
  /// The tangential history of the new rows carried over by pair identity from this list,
  /// in the new slots.
  std::vector<Vec3> carried_history(const CandidateRows& rows, Index n);
  /// The bonds broken since the last build hand their contact's history to their pairs in
  /// the new rows (a bond's i may be its pair's j: the relative velocity, and the history,
  /// change sign), and the loads of the step they broke in, their contact's, are cleared:
  /// the bond kernel passes over broken bonds.
  static void take_bond_history(BondStore& bonds, const CandidateRows& rows, std::vector<Vec3>& history);
  /// Takes the rows (and their history) as the list; `capsules`: some particle has a straight
  /// part (the row entries' slots are kept where they are not the rows' order).
  void assign(const CandidateRows& rows, const std::vector<Vec3>& history, bool capsules);
  kernels::PairView view();
  Index size() const { return n_; }
  bool capsules() const { return capsules_; }
  /// Pairs in contact at the last step.
  Index touching();
  /// The candidate pairs as (i, j), i < j, in row order (host copy).
  std::vector<std::pair<int, int>> list();
  /// Each slot's particles (i < j) and tangential history (host copies).
  void history(std::vector<std::pair<int, int>>& pairs, std::vector<Vec3>& shear);
  /// The rows and each slot's particles (host copies), for a new plan of the sweep.
  void rows_of_slots(std::vector<Index>& off, std::vector<int>& si, std::vector<int>& sj);
  std::size_t bytes() const;
  /// Every member a checkpoint holds, as f(name, member) (core/checkpoint.cpp): the slots'
  /// order, history and load buffers change later steps' bits, so they are kept, not found
  /// again.
  /// The build's gaps are not kept, and dropped here: they change no value, and a
  /// restored list has none until its first build (PairView::gap empty: no batch passed over).
  template <class V> void visit_state(V&& visit) {
    visit("n", n_); visit("capsules", capsules_); visit("i", pi_); visit("j", pj_); visit("shear", shear_);
    visit("F", F_); visit("Ti", Ti_); visit("Tj", Tj_); visit("touching", touching_); visit("off", off_);
    visit("slot", slot_);
    gap_.assign(std::vector<float>{});
  }

 private:
  /// Row entry e's slot (slot_'s host copy; empty: the row order).
  Index slot_of(Index e) const { return slot_.size() > 0 ? static_cast<Index>(slot_[e]) : e; }
  Index n_ = 0;
  bool capsules_ = true;
  /// Fewer than half the pairs touched at the build (kernels::PairView::sparse). Not kept in
  /// checkpoints: it changes no value, and a restart finds it again at its first build.
  bool sparse_ = false;
  Array<float> gap_;
  Array<int> pi_, pj_;
  Array<Vec3> shear_, F_, Ti_, Tj_;
  Array<unsigned char> touching_;
  Array<Index> off_;
  Array<int> slot_;
};

/// Each particle's load entries (kernels::IncidenceView), built with the pairs.
class LoadList {
 public:
  void build(Index n, const CandidateRows& rows, const BondStore& bonds);
  kernels::IncidenceView view();
  std::size_t bytes() const { return off_.bytes() + load_.bytes(); }
  /// Every member a checkpoint holds, as f(name, member) (core/checkpoint.cpp).
  template <class V> void visit_state(V&& visit) { visit("off", off_); visit("load", load_); }

 private:
  Array<Index> off_;
  Array<kernels::LoadEntry> load_;
};

/// The reference points of the half-skin rule (docs/model.md 10): each particle's axis end
/// points at the last build (the first ends of all n particles, then the second ends, so
/// that a sphere, whose ends coincide, has only the first), as integrate_first measures its
/// displacement from them, and their common shift since (shift).
class SkinReferences {
 public:
  /// The particles' end points now; the shift back to zero.
  void reset(const ParticleStore& P);
  /// Moves the references by the particles' common displacement where that keeps every
  /// pair list and wall candidate valid (see neighbours.cpp); whether it did.
  bool shift(ParticleStore& P, double skin, double geometry_moved);
  /// Whether a reference point moved more than a half skin (maxd2: the largest squared
  /// displacement): the next step's start shifts the references or builds the lists.
  static bool stretched(double maxd2, double skin) { return maxd2 > 0.25 * skin * skin; }
  /// The references' total shift since the last build.
  const Vec3& shifted() const { return shift_; }
  backend::Span<Vec3> span() { return x_ref_.span(); }
  /// Each particle's displacement from its references (kernels::ParticleView::moved): zero
  /// at a build, written by every start.
  backend::Span<double> moved() { return moved_.span(); }
  std::size_t bytes() const { return x_ref_.bytes() + moved_.bytes(); }
  /// Every member a checkpoint holds, as f(name, member) (core/checkpoint.cpp).
  template <class V> void visit_state(V&& visit) { visit("x", x_ref_); visit("shift", shift_); }

 private:
  Array<Vec3> x_ref_;
  Array<double> moved_;
  Vec3 shift_;
};

}  // namespace culm
