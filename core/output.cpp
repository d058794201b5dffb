// HDF5 + XDMF result writer (the reader: result_file.cpp). See output.hpp for the layout.
// Over 600 lines because the writer's parts share one open file's state: frames, series,
// the curve, the XDMF index and the segments a checkpoint closes and a restart continues.
#include "core/output.hpp"
#include "core/h5.hpp"

#include <fcntl.h>
#include <hdf5.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstring>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <sstream>
#include <stdexcept>
#include <system_error>
#include <type_traits>

namespace culm::output {

namespace fs = std::filesystem;
using namespace h5;

static_assert(std::is_same_v<hid_t, std::int64_t>, "ResultFile stores hid_t as int64");

namespace {

constexpr const char* kResult = "result.h5";
constexpr const char* kXdmf = "result.xdmf";
constexpr const char* kCurve = "curve.csv";
constexpr const char* kPart = ".part";

/// A name usable as one HDF5 link: not empty, no '/', not "." (and no control characters).
bool valid_name(const std::string& s) {
  if (s.empty() || s == "." || s == "..") return false;
  return std::none_of(s.begin(), s.end(), [](char c) {
    return c == '/' || static_cast<unsigned char>(c) < 0x20;
  });
}

std::string xml_escape(const std::string& s) {
  std::string out;
  for (char c : s) {
    switch (c) {
      case '&': out += "&amp;"; break;
      case '<': out += "&lt;"; break;
      case '>': out += "&gt;"; break;
      case '"': out += "&quot;"; break;
      case '\'': out += "&apos;"; break;
      default: out += c;
    }
  }
  return out;
}

std::string frame_name(std::size_t index) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%06zu", index);
  return buf;
}

/// Capsule axis R(q) * (0,0,1) for q = (w,x,y,z); divides by |q|^2 so a slightly
/// denormalised quaternion still gives a unit vector.
void capsule_axis(const double* q, double* a) {
  const double w = q[0], x = q[1], y = q[2], z = q[3];
  const double n2 = w * w + x * x + y * y + z * z;
  const double s = n2 > 0 ? 1.0 / n2 : 0.0;
  a[0] = 2.0 * (x * z + w * y) * s;
  a[1] = 2.0 * (y * z - w * x) * s;
  a[2] = (w * w - x * x - y * y + z * z) * s;
  if (n2 == 0) a[2] = 1.0;
}

std::string format_double(double v) {
  char buf[40];
  std::snprintf(buf, sizeof buf, "%.17g", v);
  return buf;
}

/// Removes a file, ignoring its absence; never throws.
void remove_quietly(const fs::path& p) {
  std::error_code ec;
  fs::remove(p, ec);
}

/// The datasets every frame has (the others are its extras).
constexpr const char* kFrameFields[] = {"position", "quaternion", "velocity", "angular_velocity", "axis",
                                        "bond_intact"};

}  // namespace

void sync_to_disk(const fs::path& p) {
  const int fd = ::open(p.c_str(), O_RDONLY);
  if (fd < 0) fail("cannot open " + p.string() + ": " + std::strerror(errno));
  const bool ok = ::fsync(fd) == 0;
  const int err = errno;
  ::close(fd);
  if (!ok) fail("cannot flush " + p.string() + " to the disk: " + std::strerror(err));
}

std::uint64_t file_digest(const fs::path& p, std::uint64_t length) {
  std::ifstream in(p, std::ios::binary);
  if (!in) fail("cannot open " + p.string());
  constexpr std::uint64_t kPrime = 1099511628211ull;
  std::uint64_t h = 14695981039346656037ull;
  std::vector<char> buf(1 << 20);
  std::uint64_t total = 0;
  while (in && total < length) {
    in.read(buf.data(), static_cast<std::streamsize>(std::min<std::uint64_t>(buf.size(), length - total)));
    const std::size_t got = static_cast<std::size_t>(in.gcount());
    std::size_t k = 0;
    for (; k + 8 <= got; k += 8) {
      std::uint64_t word;
      std::memcpy(&word, buf.data() + k, 8);
      h = (h ^ word) * kPrime;
    }
    for (; k < got; ++k) h = (h ^ static_cast<unsigned char>(buf[k])) * kPrime;
    total += got;
  }
  return (h ^ total) * kPrime;
}

// ---------------------------------------------------------------------------------------
// Writer
// ---------------------------------------------------------------------------------------

struct ResultWriter::Impl {
  struct ExtraInfo {
    std::string name;
    std::size_t components;  // 1 or 3
  };
  struct FrameInfo {
    std::string name;
    double time;
    std::vector<ExtraInfo> extras;
  };

  fs::path dir;
  struct MeshInfo {
    std::string name;
    std::size_t vertices, triangles;
    bool moving;
  };
  std::vector<MeshInfo> meshes;
  fs::path h5_part, h5_final, xdmf_part, xdmf_final, csv_part, csv_final, joined;
  /// The segment being written (number `segment`: 0, result.h5.part, holds the header);
  /// closed from a checkpoint to the next write.
  Handle file;
  std::size_t segment = 0;
  OutputState kept;   ///< the segments closed at the last checkpoint
  std::size_t n = 0, b = 0;
  std::vector<FrameInfo> frames;
  std::vector<std::string> series_names;
  bool has_curve = false;
  std::vector<double> curve_w, curve_f;   ///< curve.csv's
  bool committed = false;
  bool renamed = false;  // commit() got as far as renaming (then failed, unless committed)
  bool checking = false;   // resume() checking the segments: the folder is not the writer's yet
  int compression = 0;     // set_frames(): the frames' deflate level (0: none)
  bool frames_on = true;   // set_frames(): false, write_frame() writes nothing

  void set_paths(const fs::path& d) {
    dir = d;
    h5_final = d / kResult;
    h5_part = d / (std::string(kResult) + kPart);
    xdmf_final = d / kXdmf;
    xdmf_part = d / (std::string(kXdmf) + kPart);
    csv_final = d / kCurve;
    csv_part = d / (std::string(kCurve) + kPart);
    joined = d / (std::string(kResult) + ".join");
  }
  fs::path segment_path(std::size_t k) const {
    return k == 0 ? h5_part : fs::path(h5_part.string() + "." + std::to_string(k));
  }
  /// Removes segments `first` and later (a run's after its checkpoint, or an earlier run's).
  void remove_segments_from(std::size_t first) const {
    std::error_code ec;
    for (const auto& e : fs::directory_iterator(dir, ec)) {
      const std::string name = e.path().filename().string(), stem = std::string(kResult) + kPart + ".";
      if (name.rfind(stem, 0) != 0 || name.size() == stem.size()) continue;
      const std::string num = name.substr(stem.size());
      if (std::all_of(num.begin(), num.end(), [](char c) { return c >= '0' && c <= '9'; }) &&
          std::stoull(num) >= first)
        remove_quietly(e.path());
    }
    if (first == 0) remove_quietly(h5_part);
  }

  /// The segment being written, opened (after a checkpoint: a new one, /frames only).
  hid_t require_open(const char* what) {
    if (committed) throw std::logic_error(std::string("culm output: ") + what + " after commit()");
    if (!file.valid()) {
      const fs::path p = segment_path(segment);
      file = Handle(H5Fcreate(p.string().c_str(), H5F_ACC_TRUNC, H5P_DEFAULT, H5P_DEFAULT), H5Fclose,
                    "cannot create " + p.string());
      make_group(file.get(), "frames");
    }
    return file.get();
  }

  /// Opens (creating as needed) a child group of the root.
  Handle open_or_create_group(const std::string& name) {
    const hid_t f = file.get();
    if (H5Lexists(f, name.c_str(), H5P_DEFAULT) > 0)
      return Handle(H5Gopen2(f, name.c_str(), H5P_DEFAULT), H5Gclose, "cannot open " + name);
    return make_group(f, name);
  }

  void write_header(const RunInfo& info, const StaticData& data);
  /// What segment p holds: its frames, series and curve (the first: the sizes too).
  void read_segment(const fs::path& p, bool first);
  /// result.h5 from several segments: a copy of the first with the others' frames, series,
  /// curve and root attributes added.
  void join(const std::vector<fs::path>& segments, const fs::path& out) const;
  std::string xdmf_text() const;
  /// curve.csv.part from the curve.
  void write_csv() const {
    std::ofstream csv(csv_part, std::ios::trunc);
    if (!csv) fail("cannot open " + csv_part.string());
    csv << "deflection_mm,force_N\n";
    for (std::size_t i = 0; i < curve_f.size(); ++i)
      csv << format_double(curve_w[i] * 1e3) << ',' << format_double(curve_f[i]) << '\n';
    csv.close();
    if (!csv) fail("cannot write " + csv_part.string());
  }
};

ResultWriter::ResultWriter(const fs::path& dir, const RunInfo& info, const StaticData& data)
    : impl_(std::make_unique<Impl>()) {
  Impl& m = *impl_;
  m.n = data.id.size();
  if (data.type.size() != m.n || data.world.size() != m.n || data.radius.size() != m.n ||
      data.length.size() != m.n)
    throw std::invalid_argument("culm output: id, type, world, radius, length differ in size");
  if (data.bond_pairs.size() % 2 != 0)
    throw std::invalid_argument("culm output: bond_pairs must hold 2 indices per bond");
  m.b = data.bond_pairs.size() / 2;
  if (data.bond_type.size() != m.b)
    throw std::invalid_argument("culm output: bond_type must hold one entry per bond");
  for (std::int64_t p : data.bond_pairs)
    if (p < 0 || static_cast<std::size_t>(p) >= m.n)
      throw std::invalid_argument("culm output: bond particle index out of range");
  for (const StaticData::Mesh& me : data.meshes) {
    if (!valid_name(me.name) || me.name == "particles" || me.name == "bonds" || me.name == "run")
      throw std::invalid_argument("culm output: bad mesh name '" + me.name + "'");
    for (const StaticData::Mesh& o : data.meshes)
      if (&o != &me && o.name == me.name) throw std::invalid_argument("culm output: mesh '" + me.name + "' given twice");
    if (me.vertices.size() % 3 != 0 || me.triangles.size() % 3 != 0 || me.area.size() * 3 != me.triangles.size())
      throw std::invalid_argument("culm output: mesh '" + me.name + "': 3V coordinates, 3T indices and T areas");
    for (std::int64_t v : me.triangles)
      if (v < 0 || static_cast<std::size_t>(v) >= me.vertices.size() / 3)
        throw std::invalid_argument("culm output: mesh '" + me.name + "': vertex index out of range");
    m.meshes.push_back({me.name, me.vertices.size() / 3, me.area.size(), me.moving});
  }

  std::error_code ec;
  fs::create_directories(dir, ec);
  if (ec) fail("cannot create directory " + dir.string() + ": " + ec.message());
  m.set_paths(dir);

  m.file = Handle(H5Fcreate(m.h5_part.string().c_str(), H5F_ACC_TRUNC, H5P_DEFAULT, H5P_DEFAULT),
                  H5Fclose, "cannot create " + m.h5_part.string());
  // The directory now belongs to this run: drop results of an earlier one.
  remove_quietly(m.h5_final);
  remove_quietly(m.xdmf_final);
  remove_quietly(m.xdmf_part);
  remove_quietly(m.csv_final);
  remove_quietly(m.csv_part);
  remove_quietly(m.joined);
  m.remove_segments_from(1);

  try {
    m.write_header(info, data);
  } catch (...) {
    m.file.reset();  // the destructor does not run for a throwing constructor
    remove_quietly(m.h5_part);
    throw;
  }
}

void ResultWriter::Impl::write_header(const RunInfo& info, const StaticData& data) {
  const hid_t f = file.get();
  write_string_attribute(f, "culm_version", info.culm_version);
  write_string_attribute(f, "backend", info.backend);
  const std::int32_t threads = info.threads;
  write_scalar_attribute(f, "threads", H5T_STD_I32LE, H5T_NATIVE_INT32, &threads);
  write_scalar_attribute(f, "seed", H5T_STD_U64LE, H5T_NATIVE_UINT64, &info.seed);
  write_string_attribute(f, "deck", info.deck);

  const hsize_t hn = n, hb = b;
  {
    Handle g = make_group(f, "particles");
    write_int64s(g.get(), "id", {hn}, data.id.data());
    write_int32s(g.get(), "type", data.type);
    write_int32s(g.get(), "world", data.world);
    write_doubles(g.get(), "radius", {hn}, data.radius.data());
    write_doubles(g.get(), "length", {hn}, data.length.data());
    write_string_array_attribute(g.get(), "type_names", data.type_names);
  }
  {
    Handle g = make_group(f, "bonds");
    write_int64s(g.get(), "pairs", {hb, 2}, data.bond_pairs.data());
    write_int32s(g.get(), "type", data.bond_type);
  }
  if (!data.meshes.empty()) {
    Handle gm = make_group(f, "meshes");
    for (const StaticData::Mesh& me : data.meshes) {
      Handle g = make_group(gm.get(), me.name);
      write_doubles(g.get(), "vertices", {me.vertices.size() / 3, 3}, me.vertices.data());
      write_int64s(g.get(), "triangles", {me.triangles.size() / 3, 3}, me.triangles.data());
      write_doubles(g.get(), "area", {me.area.size()}, me.area.data());
      const std::int32_t moving = me.moving ? 1 : 0;
      write_scalar_attribute(g.get(), "moving", H5T_STD_I32LE, H5T_NATIVE_INT32, &moving);
      // its place among the meshes (a restart's writer reads them back in this order)
      const std::int32_t index = static_cast<std::int32_t>(&me - data.meshes.data());
      write_scalar_attribute(g.get(), "index", H5T_STD_I32LE, H5T_NATIVE_INT32, &index);
    }
  }
  make_group(f, "frames");
}

ResultWriter::ResultWriter() : impl_(std::make_unique<Impl>()) {}

ResultWriter::~ResultWriter() {
  if (!impl_ || impl_->committed || impl_->checking) return;
  Impl& m = *impl_;
  m.file.reset();
  // the segments the last checkpoint holds stay with it
  for (std::size_t k = m.kept.segments(); k <= m.segment; ++k) remove_quietly(m.segment_path(k));
  remove_quietly(m.joined);
  remove_quietly(m.xdmf_part);
  remove_quietly(m.csv_part);
  if (m.renamed) {  // a commit() that failed half way must not leave a complete-looking run
    remove_quietly(m.h5_final);
    remove_quietly(m.xdmf_final);
    remove_quietly(m.csv_final);
  }
}

ResultWriter::ResultWriter(ResultWriter&&) noexcept = default;
ResultWriter& ResultWriter::operator=(ResultWriter&& o) noexcept {
  if (this != &o) {
    ResultWriter discard(std::move(*this));  // runs the uncommitted cleanup of *this
    impl_ = std::move(o.impl_);
  }
  return *this;
}

void ResultWriter::Impl::read_segment(const fs::path& p, bool first) {
  const ResultFile r(p);
  if (first) {
    n = r.dims("/particles/id").at(0);
    b = r.dims("/bonds/type").at(0);
    if (r.exists("/meshes")) {
      const std::vector<std::string> names = r.list("/meshes");
      meshes.resize(names.size());
      for (const std::string& name : names) {
        const std::string at = "/meshes/" + name;
        const std::int64_t k = r.int_attribute("index", at);
        if (k < 0 || static_cast<std::size_t>(k) >= names.size()) fail(p.string() + ": bad index of mesh " + name);
        meshes[static_cast<std::size_t>(k)] = {name, r.dims(at + "/vertices").at(0), r.dims(at + "/triangles").at(0),
                                               r.int_attribute("moving", at) != 0};
      }
    }
  }
  for (const std::string& name : r.frame_names()) {
    const std::string at = "/frames/" + name;
    FrameInfo info{name, r.double_attribute("time", at), {}};
    for (const std::string& field : r.list(at))
      if (field != "meshes" &&
          std::find(std::begin(kFrameFields), std::end(kFrameFields), field) == std::end(kFrameFields))
        info.extras.push_back({field, r.dims(at + "/" + field).size() == 2 ? std::size_t{3} : std::size_t{1}});
    frames.push_back(std::move(info));
  }
  if (r.exists("/series"))
    for (const std::string& name : r.list("/series")) series_names.push_back(name);
  if (r.exists("/curve")) {
    has_curve = true;
    curve_w = r.read_double("/curve/deflection").data;
    curve_f = r.read_double("/curve/force").data;
  }
}

ResultWriter ResultWriter::resume(const fs::path& dir, const OutputState& state) {
  ResultWriter w;
  Impl& m = *w.impl_;
  m.set_paths(dir);
  m.checking = true;
  if (state.segments() == 0 || state.segment_digest.size() != state.segments())
    throw std::invalid_argument("culm output: a checkpoint without output to continue");
  // every check before anything is removed: a refused restart leaves the folder as it was
  for (std::size_t k = 0; k < state.segments(); ++k) {
    const fs::path p = m.segment_path(k);
    std::error_code ec;
    const bool there = fs::is_regular_file(p, ec);
    if (!there || fs::file_size(p, ec) != state.segment_bytes[k] || file_digest(p) != state.segment_digest[k])
      throw std::invalid_argument(p.string() + ": " + (there ? "not" : "missing:") +
                                  " the output the checkpoint holds (the run's output up to it; it must stay "
                                  "unchanged beside checkpoint.h5)");
    try {
      m.read_segment(p, k == 0);
    } catch (const std::runtime_error& e) {
      throw std::invalid_argument(p.string() + ": unreadable: " + e.what());
    }
  }
  if (static_cast<std::int64_t>(m.frames.size()) != state.frames)
    throw std::invalid_argument((dir / kResult).string() + ".part: " + std::to_string(m.frames.size()) +
                                " frames, the checkpoint says " + std::to_string(state.frames));
  // what the run wrote after its checkpoint goes; frames go on in a new segment
  m.checking = false;
  m.remove_segments_from(state.segments());
  remove_quietly(m.joined);
  remove_quietly(m.xdmf_part);
  remove_quietly(m.csv_part);
  m.kept = state;
  m.segment = state.segments();
  return w;
}

OutputState ResultWriter::checkpoint() {
  Impl& m = *impl_;
  if (m.committed) throw std::logic_error("culm output: checkpoint() after commit()");
  if (m.file.valid()) {
    const fs::path p = m.segment_path(m.segment);
    if (H5Fflush(m.file.get(), H5F_SCOPE_GLOBAL) < 0 || !m.file.reset()) fail("cannot close " + p.string());
    sync_to_disk(p);
    m.kept.segment_bytes.push_back(static_cast<std::uint64_t>(fs::file_size(p)));
    m.kept.segment_digest.push_back(file_digest(p));
    ++m.segment;
  }
  m.kept.frames = static_cast<std::int64_t>(m.frames.size());
  return m.kept;
}

void ResultWriter::Impl::join(const std::vector<fs::path>& segments, const fs::path& out) const {
  std::error_code ec;
  fs::copy_file(segments.front(), out, fs::copy_options::overwrite_existing, ec);
  if (ec) fail("cannot copy " + segments.front().string() + ": " + ec.message());
  Handle dst(H5Fopen(out.string().c_str(), H5F_ACC_RDWR, H5P_DEFAULT), H5Fclose, "cannot open " + out.string());
  const auto copy = [&](hid_t src, const std::string& path) {
    if (H5Ocopy(src, path.c_str(), dst.get(), path.c_str(), H5P_DEFAULT, H5P_DEFAULT) < 0)
      fail("cannot copy " + path + " into " + out.string());
  };
  for (std::size_t k = 1; k < segments.size(); ++k) {
    const std::string name = segments[k].string();
    Handle src(H5Fopen(name.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT), H5Fclose, "cannot open " + name);
    for (const std::string& f : member_names(src.get(), "frames")) copy(src.get(), "/frames/" + f);
    if (H5Lexists(src.get(), "series", H5P_DEFAULT) > 0) {
      if (H5Lexists(dst.get(), "series", H5P_DEFAULT) <= 0) make_group(dst.get(), "series");
      for (const std::string& f : member_names(src.get(), "series")) copy(src.get(), "/series/" + f);
    }
    if (H5Lexists(src.get(), "curve", H5P_DEFAULT) > 0) copy(src.get(), "/curve");
    // a later segment's root attributes are set_attribute()'s doubles
    H5O_info_t info;
    if (H5Oget_info2(src.get(), &info, H5O_INFO_NUM_ATTRS) < 0) fail("cannot query " + name);
    for (hsize_t a = 0; a < info.num_attrs; ++a) {
      Handle attr(H5Aopen_by_idx(src.get(), ".", H5_INDEX_NAME, H5_ITER_INC, a, H5P_DEFAULT, H5P_DEFAULT), H5Aclose,
                  "cannot open an attribute of " + name);
      char an[256];
      double v = 0;
      if (H5Aget_name(attr.get(), sizeof an, an) < 0 || H5Aread(attr.get(), H5T_NATIVE_DOUBLE, &v) < 0)
        fail("cannot read an attribute of " + name);
      write_scalar_attribute(dst.get(), an, H5T_IEEE_F64LE, H5T_NATIVE_DOUBLE, &v);
    }
  }
  if (H5Fflush(dst.get(), H5F_SCOPE_GLOBAL) < 0 || !dst.reset()) fail("cannot close " + out.string());
}

const fs::path& ResultWriter::dir() const { return impl_->dir; }
std::size_t ResultWriter::frame_count() const { return impl_->frames.size(); }

void ResultWriter::set_frames(int compression, bool frames) {
  if (compression < 0 || compression > 9) throw std::invalid_argument("culm output: a deflate level in 0..9");
  impl_->compression = compression;
  impl_->frames_on = frames;
}

void ResultWriter::write_frame(const Frame& fr) {
  Impl& m = *impl_;
  if (!m.frames_on) return;
  const hid_t file = m.require_open("write_frame()");
  const std::size_t n = m.n, b = m.b;
  if (n > 0 && (!fr.position || !fr.quaternion || !fr.velocity || !fr.angular_velocity))
    throw std::invalid_argument("culm output: frame lacks position, quaternion or velocities");
  if (b > 0 && !fr.bond_intact)
    throw std::invalid_argument("culm output: frame lacks bond_intact");

  static const char* const reserved[] = {"id", "type", "world", "radius", "length", "bond_type"};
  Impl::FrameInfo info{frame_name(m.frames.size()), fr.time, {}};
  for (const auto& [name, values] : fr.extra) {
    if (!valid_name(name))
      throw std::invalid_argument("culm output: bad extra field name '" + name + "'");
    for (const char* r : reserved)
      if (name == r)
        throw std::invalid_argument("culm output: extra field '" + name + "' clashes");
    for (const char* r : kFrameFields)
      if (name == r)
        throw std::invalid_argument("culm output: extra field '" + name + "' clashes");
    for (const auto& e : info.extras)
      if (e.name == name)
        throw std::invalid_argument("culm output: extra field '" + name + "' given twice");
    std::size_t comps = 0;
    if (values.size() == n) comps = 1;
    else if (values.size() == 3 * n) comps = 3;
    else
      throw std::invalid_argument("culm output: extra field '" + name +
                                  "' must hold N or 3N values");
    if (n == 0) comps = 1;
    info.extras.push_back({name, comps});
  }

  Handle frames(H5Gopen2(file, "frames", H5P_DEFAULT), H5Gclose, "cannot open /frames");
  Handle g = make_group(frames.get(), info.name);
  write_scalar_attribute(g.get(), "time", H5T_IEEE_F64LE, H5T_NATIVE_DOUBLE, &fr.time);
  write_scalar_attribute(g.get(), "step", H5T_STD_I64LE, H5T_NATIVE_INT64, &fr.step);
  const hsize_t hn = n;
  // a frame's per-element datasets: contiguous, or chunked and deflated (set_frames)
  const auto put = [&](const std::string& name, hid_t file_type, hid_t mem_type, const std::vector<hsize_t>& dims,
                       const void* data) {
    if (m.compression == 0 || dims[0] == 0) {
      write_dataset(g.get(), name, file_type, mem_type, dims, data);
      return;
    }
    Handle dcpl(H5Pcreate(H5P_DATASET_CREATE), H5Pclose, "cannot create dataset properties");
    std::vector<hsize_t> chunk = dims;
    chunk[0] = std::min<hsize_t>(dims[0], 65536);
    if (H5Pset_chunk(dcpl.get(), static_cast<int>(chunk.size()), chunk.data()) < 0 || H5Pset_shuffle(dcpl.get()) < 0 ||
        H5Pset_deflate(dcpl.get(), static_cast<unsigned>(m.compression)) < 0)
      fail("cannot set the compression of " + name);
    write_dataset(g.get(), name, file_type, mem_type, dims, data, H5P_DEFAULT, dcpl.get());
  };
  const auto put_doubles = [&](const std::string& name, const std::vector<hsize_t>& dims, const double* data) {
    put(name, H5T_IEEE_F64LE, H5T_NATIVE_DOUBLE, dims, data);
  };
  put_doubles("position", {hn, 3}, fr.position);
  put_doubles("quaternion", {hn, 4}, fr.quaternion);
  put_doubles("velocity", {hn, 3}, fr.velocity);
  put_doubles("angular_velocity", {hn, 3}, fr.angular_velocity);
  std::vector<double> axis(3 * n);
  for (std::size_t i = 0; i < n; ++i) capsule_axis(fr.quaternion + 4 * i, axis.data() + 3 * i);
  put_doubles("axis", {hn, 3}, axis.data());
  put("bond_intact", H5T_STD_U8LE, H5T_NATIVE_UINT8, {static_cast<hsize_t>(b)}, fr.bond_intact);
  for (std::size_t k = 0; k < fr.extra.size(); ++k) {
    const auto& values = fr.extra[k].second;
    if (info.extras[k].components == 1)
      put_doubles(info.extras[k].name, {hn}, values.data());
    else
      put_doubles(info.extras[k].name, {hn, 3}, values.data());
  }
  if (!m.meshes.empty()) {
    if (fr.meshes.size() != m.meshes.size())
      throw std::invalid_argument("culm output: a frame gives " + std::to_string(fr.meshes.size()) + " meshes, expected " +
                                  std::to_string(m.meshes.size()));
    Handle gm = make_group(g.get(), "meshes");
    for (std::size_t k = 0; k < m.meshes.size(); ++k) {
      const Impl::MeshInfo& me = m.meshes[k];
      const Frame::Mesh& fm = fr.meshes[k];
      const std::size_t nt = me.triangles;
      if (fm.normal_load.size() != nt || fm.shear_load.size() != nt || (me.moving && !fm.vertices))
        throw std::invalid_argument("culm output: mesh '" + me.name + "': a frame needs T normal and shear loads" +
                                    (me.moving ? " and the vertices of a moving mesh" : ""));
      Handle h = make_group(gm.get(), me.name);
      write_doubles(h.get(), "normal_load", {nt}, fm.normal_load.data());
      write_doubles(h.get(), "shear_load", {nt}, fm.shear_load.data());
      if (me.moving) write_doubles(h.get(), "vertices", {me.vertices, 3}, fm.vertices);
    }
  }
  m.frames.push_back(std::move(info));
}

void ResultWriter::write_series(const std::string& name, const std::vector<double>& time,
                                const std::vector<double>& value) {
  Impl& m = *impl_;
  m.require_open("write_series()");
  if (!valid_name(name))
    throw std::invalid_argument("culm output: bad series name '" + name + "'");
  if (std::find(m.series_names.begin(), m.series_names.end(), name) != m.series_names.end())
    throw std::invalid_argument("culm output: series '" + name + "' written twice");
  if (time.size() != value.size())
    throw std::invalid_argument("culm output: series '" + name + "' time/value sizes differ");
  Handle series = m.open_or_create_group("series");
  Handle g = make_group(series.get(), name);
  write_doubles(g.get(), "time", {time.size()}, time.data());
  write_doubles(g.get(), "value", {value.size()}, value.data());
  m.series_names.push_back(name);
}

void ResultWriter::write_curve(const std::vector<double>& deflection_m,
                               const std::vector<double>& force_N) {
  Impl& m = *impl_;
  m.require_open("write_curve()");
  if (m.has_curve) throw std::logic_error("culm output: write_curve() called twice");
  if (deflection_m.size() != force_N.size())
    throw std::invalid_argument("culm output: curve deflection/force sizes differ");
  {
    Handle g = make_group(m.file.get(), "curve");
    write_doubles(g.get(), "deflection", {deflection_m.size()}, deflection_m.data());
    write_doubles(g.get(), "force", {force_N.size()}, force_N.data());
    write_string_attribute(g.get(), "units", "deflection: m, force: N");
  }
  m.curve_w = deflection_m;
  m.curve_f = force_N;
  m.write_csv();
  m.has_curve = true;
}

void ResultWriter::set_attribute(const std::string& name, double value) {
  Impl& m = *impl_;
  m.require_open("set_attribute()");
  for (const char* r : {"culm_version", "backend", "threads", "seed", "deck"})
    if (name == r)
      throw std::invalid_argument("culm output: attribute '" + name + "' is reserved");
  if (!valid_name(name))
    throw std::invalid_argument("culm output: bad attribute name '" + name + "'");
  write_scalar_attribute(m.file.get(), name, H5T_IEEE_F64LE, H5T_NATIVE_DOUBLE, &value);
}

void ResultWriter::commit() {
  Impl& m = *impl_;
  if (m.committed) return;
  // the segments in order, the last one where it was written since the last checkpoint
  const bool open = m.file.valid();
  if (open) {
    const fs::path p = m.segment_path(m.segment);
    if (H5Fflush(m.file.get(), H5F_SCOPE_GLOBAL) < 0) fail("cannot flush " + p.string());
    if (!m.file.reset()) fail("cannot close " + p.string());
  }
  std::vector<fs::path> segments;
  for (std::size_t k = 0; k < m.segment + (open ? 1 : 0); ++k) segments.push_back(m.segment_path(k));
  const fs::path result = segments.size() > 1 ? m.joined : m.h5_part;
  if (segments.size() > 1) m.join(segments, result);

  {
    std::ofstream x(m.xdmf_part, std::ios::trunc);
    if (!x) fail("cannot open " + m.xdmf_part.string());
    x << m.xdmf_text();
    x.close();
    if (!x) fail("cannot write " + m.xdmf_part.string());
  }
  // a curve from before a restart (the segment that holds it) has no curve.csv.part yet
  std::error_code ec;
  if (m.has_curve && !fs::exists(m.csv_part, ec)) m.write_csv();
  m.renamed = true;
  if (m.has_curve) {
    fs::rename(m.csv_part, m.csv_final, ec);
    if (ec) fail("cannot rename " + m.csv_part.string() + ": " + ec.message());
  }
  fs::rename(result, m.h5_final, ec);
  if (ec) fail("cannot rename " + result.string() + ": " + ec.message());
  // The XDMF index appears last: its presence marks a complete run.
  fs::rename(m.xdmf_part, m.xdmf_final, ec);
  if (ec) fail("cannot rename " + m.xdmf_part.string() + ": " + ec.message());
  m.committed = true;
  if (segments.size() > 1)
    for (const fs::path& p : segments) remove_quietly(p);
}

std::string ResultWriter::Impl::xdmf_text() const {
  // A spatial collection of temporal collections ("particles", and "bonds" when B > 0):
  // ParaView's XDMF reader then names its blocks particles and bonds at every time step,
  // where a temporal collection of spatial ones gets particles[1], particles[2], ...
  const std::string N = std::to_string(n), B = std::to_string(b);
  std::ostringstream o;
  auto item = [&](const std::string& dims, const char* number_type, int precision,
                  const std::string& path) {
    o << "<DataItem Dimensions=\"" << dims << "\" NumberType=\"" << number_type
      << "\" Precision=\"" << precision << "\" Format=\"HDF\">" << kResult << ':'
      << xml_escape(path) << "</DataItem>";
  };
  auto attribute = [&](const std::string& name, const char* type, const char* center,
                       const std::string& dims, const char* number_type, int precision,
                       const std::string& path) {
    o << "          <Attribute Name=\"" << xml_escape(name) << "\" AttributeType=\"" << type
      << "\" Center=\"" << center << "\">";
    item(dims, number_type, precision, path);
    o << "</Attribute>\n";
  };
  auto grid_head = [&](const char* name, const FrameInfo& fr) {
    o << "        <Grid Name=\"" << name << "\" GridType=\"Uniform\">\n"
      << "          <Time Value=\"" << format_double(fr.time) << "\"/>\n";
  };
  auto geometry = [&](const std::string& base) {
    o << "          <Geometry GeometryType=\"XYZ\">";
    item(N + " 3", "Float", 8, base + "position");
    o << "</Geometry>\n";
  };

  o << "<?xml version=\"1.0\" ?>\n"
       "<!DOCTYPE Xdmf SYSTEM \"Xdmf.dtd\" []>\n"
       "<Xdmf Version=\"3.0\" xmlns:xi=\"http://www.w3.org/2001/XInclude\">\n"
       "  <Domain>\n"
       "    <Grid Name=\"run\" GridType=\"Collection\" CollectionType=\"Spatial\">\n"
       "      <Grid Name=\"particles\" GridType=\"Collection\" CollectionType=\"Temporal\">\n";
  for (const FrameInfo& fr : frames) {
    const std::string base = "/frames/" + fr.name + "/";
    grid_head("particles", fr);
    o << "          <Topology TopologyType=\"Polyvertex\" NumberOfElements=\"" << N
      << "\" NodesPerElement=\"1\"/>\n";
    geometry(base);
    attribute("velocity", "Vector", "Node", N + " 3", "Float", 8, base + "velocity");
    attribute("angular_velocity", "Vector", "Node", N + " 3", "Float", 8,
              base + "angular_velocity");
    attribute("axis", "Vector", "Node", N + " 3", "Float", 8, base + "axis");
    attribute("quaternion", "Matrix", "Node", N + " 4", "Float", 8, base + "quaternion");
    attribute("id", "Scalar", "Node", N, "Int", 8, "/particles/id");
    attribute("type", "Scalar", "Node", N, "Int", 4, "/particles/type");
    attribute("world", "Scalar", "Node", N, "Int", 4, "/particles/world");
    attribute("radius", "Scalar", "Node", N, "Float", 8, "/particles/radius");
    attribute("length", "Scalar", "Node", N, "Float", 8, "/particles/length");
    for (const ExtraInfo& e : fr.extras) {
      if (e.components == 3)
        attribute(e.name, "Vector", "Node", N + " 3", "Float", 8, base + e.name);
      else
        attribute(e.name, "Scalar", "Node", N, "Float", 8, base + e.name);
    }
    o << "        </Grid>\n";
  }
  o << "      </Grid>\n";
  if (b > 0) {
    o << "      <Grid Name=\"bonds\" GridType=\"Collection\" CollectionType=\"Temporal\">\n";
    for (const FrameInfo& fr : frames) {
      const std::string base = "/frames/" + fr.name + "/";
      grid_head("bonds", fr);
      o << "          <Topology TopologyType=\"Polyline\" NumberOfElements=\"" << B
        << "\" NodesPerElement=\"2\">";
      item(B + " 2", "Int", 8, "/bonds/pairs");
      o << "</Topology>\n";
      geometry(base);
      attribute("bond_intact", "Scalar", "Cell", B, "UChar", 1, base + "bond_intact");
      attribute("bond_type", "Scalar", "Cell", B, "Int", 4, "/bonds/type");
      o << "        </Grid>\n";
    }
    o << "      </Grid>\n";
  }
  // each mesh: its triangles, at each frame where it is then and with each triangle's loads
  for (const MeshInfo& me : meshes) {
    const std::string T = std::to_string(me.triangles), V = std::to_string(me.vertices);
    o << "      <Grid Name=\"" << xml_escape(me.name) << "\" GridType=\"Collection\" CollectionType=\"Temporal\">\n";
    for (const FrameInfo& fr : frames) {
      const std::string base = "/frames/" + fr.name + "/meshes/" + me.name + "/";
      grid_head(xml_escape(me.name).c_str(), fr);
      o << "          <Topology TopologyType=\"Triangle\" NumberOfElements=\"" << T << "\">";
      item(T + " 3", "Int", 8, "/meshes/" + me.name + "/triangles");
      o << "</Topology>\n";
      o << "          <Geometry GeometryType=\"XYZ\">";
      item(V + " 3", "Float", 8, me.moving ? base + "vertices" : "/meshes/" + me.name + "/vertices");
      o << "</Geometry>\n";
      attribute("normal_load", "Scalar", "Cell", T, "Float", 8, base + "normal_load");
      attribute("shear_load", "Scalar", "Cell", T, "Float", 8, base + "shear_load");
      attribute("area", "Scalar", "Cell", T, "Float", 8, "/meshes/" + me.name + "/area");
      o << "        </Grid>\n";
    }
    o << "      </Grid>\n";
  }
  o << "    </Grid>\n"
       "  </Domain>\n"
       "</Xdmf>\n";
  return o.str();
}

}  // namespace culm::output
