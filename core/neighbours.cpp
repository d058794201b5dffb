#include "core/neighbours.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>

#include "kernels/capsule.hpp"

namespace culm {
using namespace math;

PairExclusion PairExclusion::intact_bonds(BondStore& bonds, Index n) {
  PairExclusion excluded;
  if (bonds.size() == 0) return excluded;
  bonds.status.to_host();
  const Index nb = bonds.size();
  excluded.off.assign(static_cast<std::size_t>(n + 1), 0);
  for (Index k = 0; k < nb; ++k)
    if (bonds.status[k] == kernels::kBondIntact) excluded.off[std::min(bonds.i[k], bonds.j[k]) + 1]++;
  for (Index i = 0; i < n; ++i) excluded.off[i + 1] += excluded.off[i];
  excluded.j.resize(static_cast<std::size_t>(excluded.off[n]));
  std::vector<Index> fill(excluded.off.begin(), excluded.off.end() - 1);
  for (Index k = 0; k < nb; ++k)
    if (bonds.status[k] == kernels::kBondIntact)
      excluded.j[fill[std::min(bonds.i[k], bonds.j[k])]++] = std::max(bonds.i[k], bonds.j[k]);
  for (Index i = 0; i < n; ++i)
    std::sort(excluded.j.begin() + excluded.off[i], excluded.j.begin() + excluded.off[i + 1]);
  return excluded;
}

void find_candidates(const ParticleStore& P, double extra, std::vector<Index>& off, std::vector<int>& nbr,
                     const PairExclusion& excluded) {
  const CellGrid grid(P, extra);
  find_candidates(P, grid, extra, off, nbr, excluded);
}

void find_candidates(const ParticleStore& P, const CellGrid& grid, double extra, std::vector<Index>& off,
                     std::vector<int>& nbr, const PairExclusion& excluded) {
  const Index n = P.size();
  off.assign(static_cast<std::size_t>(n + 1), 0);
  nbr.clear();
  if (n == 0) return;
  const long dims[3] = {grid.dim(0), grid.dim(1), grid.dim(2)};
  const CellGrid::Member* members = grid.members();
  constexpr Index kGroup = CellGrid::kGroup;
  // i's candidates j > i, in two steps: the bounding spheres of the 27 cells' members
  // tested without a branch (a candidate's index is written always, and counted where
  // it passes: half of the members fail j > i at random, which a branch mispredicts),
  // then the few that pass against the capsules' segments and the exclusions
  auto visit = [&](Index i, std::vector<int>& near, auto&& emit) {
    const long c = grid.cell_of(i);
    const long cx = c % dims[0], cy = (c / dims[0]) % dims[1], cz = c / (dims[0] * dims[1]);
    const Vec3 xi = P.x[i];
    const double rbi = P.radius[i] + P.hl[i] + extra;
    const int wi = P.world[i];
    // the three cells of a row along x are consecutive cells: one run of members each
    const long x0 = std::max(cx - 1, 0L), x1 = std::min(cx + 1, dims[0] - 1);
    Index runs[9][2];
    int nruns = 0;
    std::size_t members_seen = 0;
    for (long dz = -1; dz <= 1; ++dz) {
      const long z = cz + dz; if (z < 0 || z >= dims[2]) continue;
      for (long dy = -1; dy <= 1; ++dy) {
        const long y = cy + dy; if (y < 0 || y >= dims[1]) continue;
        const long row = (z * dims[1] + y) * dims[0];
        runs[nruns][0] = grid.start(row + x0);
        runs[nruns][1] = grid.start(row + x1 + 1);
        members_seen += static_cast<std::size_t>(runs[nruns][1] - runs[nruns][0]);
        ++nruns;
      }
    }
    if (near.size() < members_seen + kGroup) near.resize(members_seen + kGroup);
    std::size_t nn = 0;
    // kGroup members at a time (the entries past a run's end masked off): a run of up to
    // kGroup members, the usual case, is one turn of a loop whose end is predicted
    for (int r = 0; r < nruns; ++r) {
      const Index m1 = runs[r][1];
      for (Index m = runs[r][0]; m < m1; m += kGroup)
        for (Index u = 0; u < kGroup; ++u) {
          const CellGrid::Member& q = members[m + u];
          const double rc = rbi + q.rb;
          const double dx = q.x - xi.x, dy = q.y - xi.y, dz = q.z - xi.z;
          const bool keep = (m + u < m1) & (q.j > i) & (q.world == wi) & !(dx * dx + dy * dy + dz * dz >= rc * rc);
          near[nn] = q.j;
          nn += keep ? 1 : 0;
        }
    }
    if (nn == 0) return;
    const kernels::Segment si = kernels::capsule_segment(xi, kernels::particle_axis(P.q[i]), P.hl[i]);
    // the exclusions first: a bonded stalk's bounding spheres pass its bonded neighbours,
    // which a look at i's few bonds passes over without their segments' distance
    for (std::size_t q = 0; q < nn; ++q) {
      const int j = near[q];
      if (excluded.has(i, j)) continue;
      if (P.hl[i] > 0 || P.hl[j] > 0) {
        const kernels::Segment sj = kernels::capsule_segment(P.x[j], kernels::particle_axis(P.q[j]), P.hl[j]);
        const kernels::ContactGeom g = kernels::segment_contact(si.P, si.d, P.radius[i], sj.P, sj.d, P.radius[j]);
        if (-g.overlap >= extra) continue;
      }
      emit(j);
    }
  };
  // One visit per row: chunks of rows fill their own buffers in parallel (host data; not
  // below two chunks, where one thread does all the work and the fork/join is pure
  // overhead), each row sorted by j, then the buffers are joined in row order.
  constexpr Index kChunk = 256;
  const Index nchunks = (n + kChunk - 1) / kChunk;
  std::vector<std::vector<int>> bufs(static_cast<std::size_t>(nchunks));
  Index* o = off.data();
  backend::host_dynamic_for(nchunks, [&](Index c) {
    // filled here, moved into bufs at the end: the vectors' headers in bufs share cache
    // lines, and a push_back writes its vector's end pointer
    std::vector<int> b;
    b.reserve(static_cast<std::size_t>(8 * kChunk));
    std::vector<int> near;
    const Index iend = std::min(n, (c + 1) * kChunk);
    for (Index i = c * kChunk; i < iend; ++i) {
      const std::size_t s0 = b.size();
      visit(i, near, [&](int j) { b.push_back(j); });
      std::sort(b.begin() + static_cast<std::ptrdiff_t>(s0), b.end());
      o[i + 1] = static_cast<Index>(b.size() - s0);   // the row's length, summed below
    }
    bufs[static_cast<std::size_t>(c)] = std::move(b);
  });
  for (Index i = 0; i < n; ++i) o[i + 1] += o[i];
  nbr.resize(static_cast<std::size_t>(o[n]));
  for (Index c = 0; c < nchunks; ++c) {
    const std::vector<int>& b = bufs[static_cast<std::size_t>(c)];
    std::copy(b.begin(), b.end(), nbr.begin() + static_cast<std::ptrdiff_t>(o[c * kChunk]));
  }
}

namespace {
/// Each candidate pair's slot in the pair arrays, for the rows off, nbr (find_candidates):
/// with `partition` each sensor block's pairs (the rows of its first particles, a range the
/// sweep's plan keeps whole) are stored those whose bodies touch now first, then the
/// others, each part in row order; without, in row order. The capsule pair kernel computes
/// a batch of pairs in full where one of its pairs touches (the law, the velocities, the
/// stores): in the bending sample of the rounds before its bonded pairs' contacts moved
/// to the bond kernel, whose rows alternated between a ring neighbour that touches and a
/// neighbour in the next ring that does not, every batch held one; stored so, the batches
/// of the pairs apart are decided on their distances alone until their pairs come close (a
/// neighbour build puts them with those that touch). Every pair's
/// arithmetic is the same in any slot and each particle sums its loads in row order
/// (build_load_list), so results do not depend on the slots. Beds of spheres keep the row
/// order: their kernel compacts the touching pairs of each scan itself (pair_range).
std::vector<int> pair_slots(const ParticleStore& P, const std::vector<Index>& off, const std::vector<int>& nbr,
                            bool partition, Index& touching, std::vector<float>& gap) {
  const Index n = P.size(), np = static_cast<Index>(nbr.size());
  if (np > static_cast<Index>(std::numeric_limits<int>::max()))
    throw std::length_error("culm: " + std::to_string(np) + " candidate pairs are more than 32-bit slots hold");
  std::vector<int> slot(static_cast<std::size_t>(np));
  if (!partition) {
    for (Index e = 0; e < np; ++e) slot[e] = static_cast<int>(e);
    return slot;
  }
  std::vector<unsigned char> touch(static_cast<std::size_t>(np));
  touching = 0;
  std::vector<float> gap_e(static_cast<std::size_t>(np));
  const auto segment = [&](Index k) { return kernels::capsule_segment(P.x[k], kernels::particle_axis(P.q[k]), P.hl[k]); };
  for (Index i = 0; i < n; ++i) {
    if (off[i] == off[i + 1]) continue;
    const kernels::Segment si = segment(i);
    for (Index e = off[i]; e < off[i + 1]; ++e) {
      const int j = nbr[e];
      const kernels::Segment sj = segment(j);
      const double overlap = kernels::segment_contact(si.P, si.d, P.radius[i], sj.P, sj.d, P.radius[j]).overlap;
      touch[e] = overlap > 0;
      touching += touch[e];
      // the gap less 1e-9 of the radii (the pair kernel's own distance of the same points
      // differs from this one in its last bits), rounded down to a float
      const double g = -overlap - 1e-9 * (P.radius[i] + P.radius[j]);
      float gf = static_cast<float>(g);
      if (static_cast<double>(gf) > g) gf = std::nextafter(gf, -std::numeric_limits<float>::infinity());
      gap_e[e] = gf;
    }
  }
  const Index S = kernels::kSensorBlock;
  for (Index b0 = 0; b0 < n; b0 += S) {
    const Index e0 = off[b0], e1 = off[std::min(n, b0 + S)];
    Index next = e0;
    for (int part = 1; part >= 0; --part)
      for (Index e = e0; e < e1; ++e)
        if (touch[e] == part) slot[e] = static_cast<int>(next++);
  }
  gap.resize(static_cast<std::size_t>(np));
  for (Index e = 0; e < np; ++e) gap[slot[e]] = gap_e[e];
  return slot;
}
}  // namespace

CandidateRows CandidateList::find(const ParticleStore& P, const CellGrid& grid, double skin, const PairExclusion& excluded,
                             bool partition) {
  CandidateRows r;
  find_candidates(P, grid, skin, r.off, r.nbr, excluded);
  const Index n = P.size(), np = r.size();
  // each pair's slot in the pair arrays: the rows' order, except that with capsules each
  // sensor block's pairs are stored those that touch now first (pair_slots)
  r.slot = pair_slots(P, r.off, r.nbr, partition, r.touching, r.gap);
  r.si.resize(static_cast<std::size_t>(np));
  r.sj.resize(static_cast<std::size_t>(np));
  for (Index i = 0; i < n; ++i)
    for (Index e = r.off[i]; e < r.off[i + 1]; ++e) {
      r.si[r.slot[e]] = static_cast<int>(i);
      r.sj[r.slot[e]] = r.nbr[e];
    }
  return r;
}

std::vector<Vec3> CandidateList::carried_history(const CandidateRows& rows, Index n) {
  // both rows sorted by j; the old pair of row entry a in its slot slot_[a], the new one of
  // entry e in rows.slot[e]
  std::vector<Vec3> shear(static_cast<std::size_t>(rows.size()), Vec3{});
  if (n_ > 0) { shear_.to_host(); off_.to_host(); pj_.to_host(); slot_.to_host(); }
  const bool have_old = n_ > 0 && off_.size() == n + 1;
  for (Index i = 0; i < n; ++i) {
    Index a = have_old ? off_[i] : 0;
    const Index ae = have_old ? off_[i + 1] : 0;
    for (Index e = rows.off[i]; e < rows.off[i + 1]; ++e) {
      const int j = rows.nbr[e];
      while (a < ae && pj_[slot_of(a)] < j) ++a;
      if (a < ae && pj_[slot_of(a)] == j) shear[rows.slot[e]] = shear_[slot_of(a)];
    }
  }
  return shear;
}

void CandidateList::take_bond_history(BondStore& bonds, const CandidateRows& rows, std::vector<Vec3>& shear) {
  for (auto* a : {&bonds.contact_shear, &bonds.F, &bonds.Ti, &bonds.Tj}) a->to_host();
  bonds.contact_touching.to_host();
  bonds.status.to_host();
  for (Index k = 0; k < bonds.size(); ++k) {
    if (bonds.status[k] == kernels::kBondIntact || !bonds.contact_touching[k]) continue;
    const Vec3 h = bonds.contact_shear[k];
    const int i = std::min(bonds.i[k], bonds.j[k]), j = std::max(bonds.i[k], bonds.j[k]);
    const auto row0 = rows.nbr.begin() + rows.off[i], row1 = rows.nbr.begin() + rows.off[i + 1];
    const auto at = std::lower_bound(row0, row1, j);
    if (at != row1 && *at == j) shear[rows.slot[at - rows.nbr.begin()]] = bonds.i[k] == i ? h : -1.0 * h;
    bonds.contact_shear[k] = Vec3{};
    bonds.contact_touching[k] = 0;
    bonds.set_loads(k, Vec3{}, Vec3{}, Vec3{});
  }
  for (auto* a : {&bonds.contact_shear, &bonds.F, &bonds.Ti, &bonds.Tj}) a->to_device();
  bonds.contact_touching.to_device();
}

void CandidateList::assign(const CandidateRows& rows, const std::vector<Vec3>& history, bool capsules) {
  const Index np = rows.size();
  n_ = np;
  capsules_ = capsules;
  pi_.assign(rows.si);
  pj_.assign(rows.sj);
  shear_.assign(history);
  off_.assign(rows.off);
  // kept where it is not the rows' order (beds of spheres: empty)
  slot_.assign(capsules ? rows.slot : std::vector<int>{});
  F_.resize(np); Ti_.resize(np); Tj_.resize(np);
  // 1 = "this pair's buffers may hold loads": the first step after a build writes them all
  touching_.assign(std::vector<unsigned char>(static_cast<std::size_t>(np), 1));
  sparse_ = rows.touching >= 0 && 2 * rows.touching < np;
  gap_.assign(rows.gap);
}

kernels::PairView CandidateList::view() {
  kernels::PairView c;
  c.n = n_;
  c.capsules = capsules_;
  c.sparse = sparse_;
  c.gap = gap_.span();
  c.gap.n = gap_.size() == n_ ? n_ : 0;
  c.i = pi_.span(); c.j = pj_.span(); c.shear = shear_.span();
  c.F = F_.span(); c.Ti = Ti_.span(); c.Tj = Tj_.span(); c.touching = touching_.span();
  c.i.n = c.j.n = c.shear.n = c.F.n = c.Ti.n = c.Tj.n = c.touching.n = n_;
  return c;
}

Index CandidateList::touching() {
  touching_.to_host();
  Index c = 0;
  for (Index e = 0; e < n_; ++e) c += touching_[e];
  return c;
}

std::vector<std::pair<int, int>> CandidateList::list() {
  pi_.to_host(); pj_.to_host(); slot_.to_host();
  std::vector<std::pair<int, int>> out;
  for (Index e = 0; e < n_; ++e) out.emplace_back(pi_[slot_of(e)], pj_[slot_of(e)]);
  return out;
}

void CandidateList::history(std::vector<std::pair<int, int>>& pairs, std::vector<Vec3>& shear) {
  pi_.to_host(); pj_.to_host(); shear_.to_host();
  pairs.clear();
  shear.clear();
  for (Index k = 0; k < n_; ++k) {
    pairs.emplace_back(pi_[k], pj_[k]);
    shear.push_back(shear_[k]);
  }
}

void CandidateList::rows_of_slots(std::vector<Index>& off, std::vector<int>& si, std::vector<int>& sj) {
  off_.to_host();
  pi_.to_host();
  pj_.to_host();
  off = off_.to_vector();
  si = pi_.to_vector();
  sj = pj_.to_vector();
}

std::size_t CandidateList::bytes() const {
  return pi_.bytes() + pj_.bytes() + shear_.bytes() + F_.bytes() + Ti_.bytes() + Tj_.bytes() + touching_.bytes() +
         off_.bytes() + slot_.bytes();
}

void LoadList::build(Index n, const CandidateRows& rows, const BondStore& bonds) {
  // each particle's loads in gather order: its pairs, then its bonds
  std::vector<Index> loff;
  std::vector<kernels::LoadEntry> load;
  const Index nb = bonds.size();
  build_load_list(n, rows.off, rows.nbr, nb, nb > 0 ? &bonds.i[0] : nullptr, nb > 0 ? &bonds.j[0] : nullptr, loff,
                  load, rows.slot.data());
  off_.assign(loff);
  load_.assign(load);
}

kernels::IncidenceView LoadList::view() {
  kernels::IncidenceView v;
  v.off = off_.span();
  v.load = load_.span();
  return v;
}

void build_load_list(Index n, const std::vector<Index>& pair_off, const std::vector<int>& pair_j, Index nbonds,
                     const int* bond_i, const int* bond_j, std::vector<Index>& off,
                     std::vector<kernels::LoadEntry>& load, const int* pair_slot) {
  using kernels::load_entry;
  constexpr Index kBytes = static_cast<Index>(sizeof(Vec3));
  static_assert(sizeof(Vec3) % 8 == 0, "byte offsets are multiples of 8: half of one leaves two bits for the kind");
  const Index np = static_cast<Index>(pair_j.size());
  // the largest offset of either kind must fit an entry (kernels::LoadEntry)
  const Index reach = kBytes * std::max(np, nbonds);
  if (reach / kernels::kLoadEntryScale > static_cast<Index>(std::numeric_limits<kernels::LoadEntry>::max() & ~3u))
    throw std::length_error("culm: " + std::to_string(np) + " candidate pairs and " + std::to_string(nbonds) +
                            " bonds are more than a load list's 32-bit entries reach (8 GiB of loads)");
  off.assign(static_cast<std::size_t>(n + 1), 0);
  for (Index i = 0; i < n; ++i) off[i + 1] = pair_off[i + 1] - pair_off[i];
  for (Index e = 0; e < np; ++e) off[pair_j[e] + 1]++;
  for (Index m = 0; m < nbonds; ++m) { off[bond_i[m] + 1]++; off[bond_j[m] + 1]++; }
  for (Index i = 0; i < n; ++i) off[i + 1] += off[i];
  load.resize(static_cast<std::size_t>(off[n]));
  std::vector<Index> fill(off.begin(), off.end() - 1);
  // the kinds in gather order: each pass appends to every particle's entries
  const auto at = [pair_slot](Index e) { return pair_slot ? static_cast<Index>(pair_slot[e]) : e; };
  for (Index i = 0; i < n; ++i)
    for (Index e = pair_off[i]; e < pair_off[i + 1]; ++e)
      load[fill[i]++] = load_entry(kBytes * at(e), kernels::kPairFirst);
  for (Index e = 0; e < np; ++e) load[fill[pair_j[e]]++] = load_entry(kBytes * at(e), kernels::kPairSecond);
  for (Index m = 0; m < nbonds; ++m) {
    load[fill[bond_i[m]]++] = load_entry(kBytes * m, kernels::kBondFirst);
    load[fill[bond_j[m]]++] = load_entry(kBytes * m, kernels::kBondSecond);
  }
}

void SkinReferences::reset(const ParticleStore& P) {
  const Index n = P.size();
  std::vector<Vec3> tips(static_cast<std::size_t>(2 * n));
  for (Index k = 0; k < n; ++k) {
    const Vec3 a = P.hl[k] * kernels::particle_axis(P.q[k]);   // as integrate_first
    tips[k] = P.x[k] - a;        // layout of integrate_first
    tips[n + k] = P.x[k] + a;
  }
  x_ref_.assign(tips);
  moved_.assign(std::vector<double>(static_cast<std::size_t>(n), 0.0));
  shift_ = Vec3{};
}

bool SkinReferences::shift(ParticleStore& particles, double skin, double geometry_moved) {
  // A pair's distance changes by at most the difference of its particles' displacements,
  // so the pair lists hold while every reference point's displacement less any one common
  // vector c stays within a half skin. c: the centre of the displacements' bounding box
  // (half its diagonal bounds them too loosely: a falling bed's spread is along z, its
  // jitter widens the box in x and y). Shifted only where that leaves a quarter of the
  // half skin to move in (else the next step would ask again), and where the geometry
  // candidates still hold: each particle has then moved at most a half skin plus the
  // total shift, which with the geometries' displacement must stay within a skin.
  particles.to_host();
  x_ref_.to_host();
  const Index n = particles.size();
  constexpr double inf = std::numeric_limits<double>::infinity();
  Vec3 lo{inf, inf, inf}, hi{-inf, -inf, -inf};
  const auto take = [&](const Vec3& d) {
    for (int a = 0; a < 3; ++a) { lo[a] = std::min(lo[a], d[a]); hi[a] = std::max(hi[a], d[a]); }
  };
  // the reference points as integrate_first measures them: a sphere's centre, a capsule's
  // two axis ends
  const auto each = [&](auto&& f) {
    for (Index k = 0; k < n; ++k) {
      if (particles.hl[k] == 0) { f(particles.x[k] - x_ref_[k]); continue; }
      const Vec3 a = particles.hl[k] * kernels::particle_axis(particles.q[k]);
      f(particles.x[k] - a - x_ref_[k]);
      f(particles.x[k] + a - x_ref_[n + k]);
    }
  };
  each(take);
  const Vec3 c = 0.5 * (lo + hi);
  const double room = 0.375 * skin;
  if (norm(shift_ + c) + geometry_moved > 0.5 * skin) return false;
  double m2 = 0;
  each([&](const Vec3& d) { m2 = std::max(m2, norm2(d - c)); });
  if (!(m2 <= room * room)) return false;
  for (Index k = 0; k < 2 * n; ++k) x_ref_[k] += c;
  x_ref_.to_device();
  shift_ += c;
  return true;
}

}  // namespace culm
