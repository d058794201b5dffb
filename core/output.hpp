#pragma once
/// \file output.hpp
/// Run results: one HDF5 file per run (DIR/result.h5) plus an XDMF index (DIR/result.xdmf)
/// that ParaView opens, and a reader for tests and tools.
///
/// Layout of result.h5:
///   root attributes  culm_version, backend, deck (strings), threads (int32), seed (uint64),
///                    and any set_attribute() values (double)
///   /particles       id (N) int64, type (N) int32, world (N) int32, radius (N), length (N);
///                    group attribute type_names (string array, one per type index)
///   /bonds           pairs (B,2) int64, type (B) int32 (empty datasets when B == 0)
///   /frames/NNNNNN   position (N,3), quaternion (N,4: w x y z), velocity (N,3),
///                    angular_velocity (N,3), axis (N,3), bond_intact (B) uint8, extras
///                    (N) or (N,3); attributes time (double), step (int64)
///   /series/NAME     time, value
///   /meshes/NAME     vertices (V,3) at t = 0, triangles (T,3) int64 (vertex indices),
///                    area (T); attribute moving (int32)
///   /frames/NNNNNN/meshes/NAME   normal_load (T), shear_load (T) (N: the force of the
///                    last step on each triangle, along its normal and across it), and
///                    vertices (V,3) of a moving mesh
///   /curve           deflection (m), force (N)
///
/// A run writes result.h5.part (and curve.csv.part, result.xdmf.part) and renames them in
/// commit(), so a killed run never leaves a file that looks complete. A run that writes
/// checkpoints (core/checkpoint.hpp) closes its output at each one (checkpoint()): the
/// frames since go to a new segment, result.h5.part.1, .2, ..., and commit() joins the
/// segments into result.h5; a restarted run continues from the segments its checkpoint
/// holds (resume(); docs/checkpoint.md).
/// Standalone: depends on no other culm header.
#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <memory>
#include <string>
#include <utility>
#include <vector>

namespace culm::output {

/// What produced the run; stored as root attributes.
struct RunInfo {
  std::string culm_version;  ///< culm version string
  std::string backend;       ///< execution backend name
  int threads = 1;           ///< threads used
  std::uint64_t seed = 0;    ///< random seed of the run
  std::string deck;          ///< resolved TOML deck text
};

/// Per-element data that does not change during the run (N particles, B bonds).
struct StaticData {
  std::vector<std::int64_t> id;    ///< N particle ids
  std::vector<int> type;           ///< N type indices (into type_names)
  std::vector<int> world;          ///< N world indices
  std::vector<double> radius;      ///< N radii (m)
  /// N total tip-to-tip capsule lengths (m); 0 for a sphere (then a sphere of the radius).
  std::vector<double> length;
  std::vector<std::int64_t> bond_pairs;  ///< 2B particle indices (0-based), pair by pair
  std::vector<int> bond_type;            ///< B bond type indices
  std::vector<std::string> type_names;   ///< name of each type index
  /// A triangle mesh: its name (an HDF5 link name, not "particles" or "bonds"), its
  /// vertices at t = 0 (3V), its triangles (3T vertex indices) and their areas (T), and
  /// whether it moves (then each frame gives its vertices).
  struct Mesh {
    std::string name;
    std::vector<double> vertices;
    std::vector<std::int64_t> triangles;
    std::vector<double> area;
    bool moving = false;
  };
  std::vector<Mesh> meshes;
};

/// One output frame. Pointers are borrowed for the duration of write_frame() only.
struct Frame {
  std::int64_t step = 0;
  double time = 0;
  const double* position = nullptr;          ///< 3N, x y z per particle
  const double* quaternion = nullptr;        ///< 4N, w x y z (body z axis = capsule axis)
  const double* velocity = nullptr;          ///< 3N
  const double* angular_velocity = nullptr;  ///< 3N
  const std::uint8_t* bond_intact = nullptr; ///< B (may be null when B == 0)
  /// Optional per-particle fields, each N (scalar) or 3N (vector) values.
  std::vector<std::pair<std::string, std::vector<double>>> extra;
  /// Each mesh of StaticData::meshes, in its order: its vertices now (3V; null for a mesh
  /// that does not move) and each triangle's normal and shear load (T each, N).
  struct Mesh {
    const double* vertices = nullptr;
    std::vector<double> normal_load, shear_load;
  };
  std::vector<Mesh> meshes;
};

/// What a checkpoint holds of a run's output: the frames written, and the size and digest
/// (file_digest) of each closed segment (result.h5.part, result.h5.part.1, ...).
struct OutputState {
  std::int64_t frames = 0;
  std::vector<std::uint64_t> segment_bytes, segment_digest;
  std::size_t segments() const { return segment_bytes.size(); }
};

/// Flushes a file's data to the disk (fsync; a folder: its entries).
void sync_to_disk(const std::filesystem::path& p);
/// A 64-bit digest of a file's bytes, its first `length` ones where given (FNV-1a over
/// 8-byte words): whether a file is still the one a checkpoint recorded.
std::uint64_t file_digest(const std::filesystem::path& p, std::uint64_t length = UINT64_MAX);

/// Writes one run's results into a directory.
///
/// Usage: construct, write_frame() any number of times, optionally write_series(),
/// write_curve(), set_attribute(), then commit(). Without commit() the destructor removes
/// all partial files. Errors throw std::runtime_error (HDF5 or file system) or
/// std::invalid_argument (inconsistent input).
class ResultWriter {
 public:
  /// Creates dir if needed, opens dir/result.h5.part and writes the root attributes,
  /// /particles and /bonds. Removes a result.h5, result.xdmf or curve.csv left in dir by
  /// an earlier run, so the directory never mixes two runs.
  ResultWriter(const std::filesystem::path& dir, const RunInfo& info, const StaticData& data);
  /// Without commit(): closes and deletes the .part files (but the segments a checkpoint
  /// holds); no result.h5/result.xdmf remains.
  ~ResultWriter();
  /// The output of a run restarted from a checkpoint: checks that dir holds the segments
  /// `state` names, unchanged (std::invalid_argument where not, with nothing written),
  /// then removes what the run wrote after that checkpoint; frames continue from
  /// state.frames in a new segment.
  static ResultWriter resume(const std::filesystem::path& dir, const OutputState& state);
  /// At a checkpoint: closes the segment written since the last one (flushed to the disk)
  /// and returns the output's state; the next write opens a new segment.
  OutputState checkpoint();
  ResultWriter(const ResultWriter&) = delete;
  ResultWriter& operator=(const ResultWriter&) = delete;
  ResultWriter(ResultWriter&&) noexcept;
  ResultWriter& operator=(ResultWriter&&) noexcept;

  /// How frames are written ([output] compression and frames, docs/output.md): with a
  /// level in 1..9 each frame's per-element datasets are chunked (up to 65536 elements a
  /// chunk) and deflated at that level after HDF5's shuffle filter (0: contiguous, as
  /// before); frames = false: write_frame writes nothing (the series and the curve only).
  void set_frames(int compression, bool frames);
  /// Appends /frames/NNNNNN (6 digits, counting frames from 0), including the derived
  /// capsule axis R(q)*(0,0,1). Extra names must be valid HDF5 link names (no '/') and
  /// not clash with the standard fields or each other.
  void write_frame(const Frame& frame);
  /// Writes /series/NAME/{time,value} (equal lengths; each name once).
  void write_series(const std::string& name, const std::vector<double>& time,
                    const std::vector<double>& value);
  /// Writes /curve/{deflection,force} (m, N) and dir/curve.csv (deflection_mm,force_N).
  /// Once per run.
  void write_curve(const std::vector<double>& deflection_m, const std::vector<double>& force_N);
  /// Sets (or replaces) a double root attribute, e.g. F_max_N.
  void set_attribute(const std::string& name, double value);
  /// Closes the file, renames result.h5.part -> result.h5 (and curve.csv), then writes
  /// result.xdmf via a .part file; with several segments, result.h5 is a copy of the first
  /// with the others' frames, series, curve and attributes added, and the segments are
  /// removed. A second call does nothing.
  void commit();
  /// The output directory.
  const std::filesystem::path& dir() const;
  /// Number of frames written so far.
  std::size_t frame_count() const;

 private:
  ResultWriter();
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

/// Read-only access to a result file (tests and tools).
/// Paths are absolute HDF5 paths ("/frames/000000/position"); errors throw std::runtime_error.
class ResultFile {
 public:
  template <class T>
  struct Array {
    std::vector<T> data;            ///< row-major values
    std::vector<std::size_t> dims;  ///< shape (1 entry for 1-D, 2 for 2-D)
  };

  explicit ResultFile(const std::filesystem::path& file);
  ~ResultFile();
  ResultFile(const ResultFile&) = delete;
  ResultFile& operator=(const ResultFile&) = delete;

  /// Whether a group or dataset exists at path.
  bool exists(const std::string& path) const;
  /// Whether object (group or dataset) carries attribute name.
  bool has_attribute(const std::string& name, const std::string& object = "/") const;
  /// A string attribute (variable or fixed length).
  std::string string_attribute(const std::string& name, const std::string& object = "/") const;
  /// A 1-D string array attribute.
  std::vector<std::string> string_array_attribute(const std::string& name,
                                                  const std::string& object = "/") const;
  /// A numeric scalar attribute converted to double / int64.
  double double_attribute(const std::string& name, const std::string& object = "/") const;
  std::int64_t int_attribute(const std::string& name, const std::string& object = "/") const;
  /// An unsigned integer attribute (e.g. the 64-bit seed).
  std::uint64_t uint_attribute(const std::string& name, const std::string& object = "/") const;
  /// A numeric dataset converted to double / int64, with its shape.
  Array<double> read_double(const std::string& path) const;
  Array<std::int64_t> read_int(const std::string& path) const;
  /// Shape of a dataset.
  std::vector<std::size_t> dims(const std::string& path) const;
  /// Member names of a group, sorted.
  std::vector<std::string> list(const std::string& group) const;
  /// Names of the frame groups under /frames, in frame order (empty when none).
  std::vector<std::string> frame_names() const;

 private:
  std::int64_t file_ = -1;  // hid_t
};

}  // namespace culm::output
