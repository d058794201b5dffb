#include "core/deck.hpp"

#include <algorithm>
#include <cerrno>
#include <cfloat>
#include <charconv>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <iomanip>

namespace culm {

bool Range::contains(double v) const {
  if (!(v == v)) return false;
  if (lo_open ? !(v > lo) : !(v >= lo)) return false;
  if (hi_open ? !(v < hi) : !(v <= hi)) return false;
  return true;
}

std::string Range::describe() const {
  std::ostringstream os;
  if (lo <= -1e308 && hi >= 1e308) return "a number";
  if (hi >= 1e308) { os << "a number " << (lo_open ? "> " : ">= ") << lo; return os.str(); }
  if (lo <= -1e308) { os << "a number " << (hi_open ? "< " : "<= ") << hi; return os.str(); }
  os << "a number in " << (lo_open ? "(" : "[") << lo << ", " << hi << (hi_open ? ")" : "]");
  return os.str();
}

namespace {
std::vector<std::string> split_path(const std::string& dotted) {
  std::vector<std::string> parts;
  std::string cur;
  for (char c : dotted) {
    if (c == '.') { parts.push_back(cur); cur.clear(); }
    else cur += c;
  }
  parts.push_back(cur);
  for (const auto& p : parts)
    if (p.empty()) throw DeckError("--set " + dotted + ": empty key in dotted path");
  return parts;
}

std::string short_syntax_error(const std::string& what) {
  // toml11 messages are multi-line with the offending line quoted; keep them whole.
  return what;
}

Toml parse_value_text(const std::string& dotted, const std::string& text) {
  // one value: a second line would be read as more keys of the TOML text and dropped
  if (text.find_first_of("\n\r") != std::string::npos)
    throw DeckError("command line --set " + dotted + ": the value holds a line break; give one value per --set");
  std::istringstream is("v = " + text + "\n");
  try {
    Toml t = toml::parse<toml::discard_comments, std::map, std::vector>(is, "--set");
    return t.as_table().at("v");
  } catch (const std::exception&) {
    return Toml(text);  // a bare word: a string
  }
}

bool has_location(const Toml& v) { return v.location().region() > 0 && v.location().file_name() != "unknown file"; }

/// The number's text as the deck wrote it (toml11 keeps each value's line and columns).
std::string token_of(const Toml& v) {
  const auto loc = v.location();
  const std::string& line = loc.line_str();
  if (!has_location(v) || loc.column() < 1 || loc.column() - 1 >= line.size()) return "";
  std::string t = line.substr(loc.column() - 1, loc.region());
  t.erase(std::remove(t.begin(), t.end(), '_'), t.end());
  return t;
}

/// What is wrong with a number as written ("" if nothing): toml11 reads an integer beyond
/// 64 bits as the nearest bound and a float beyond a double's range as +-1.8e308 (or below
/// the smallest normal double as 0 or a subnormal), both silently.
std::string bad_number(const Toml& v) {
  const std::string t = token_of(v);
  if (t.empty()) return "";
  if (v.is_integer()) {
    std::string digits = t[0] == '+' ? t.substr(1) : t;
    int base = 10;
    if (digits.size() > 2 && digits[0] == '0' && (digits[1] == 'x' || digits[1] == 'o' || digits[1] == 'b')) {
      base = digits[1] == 'x' ? 16 : digits[1] == 'o' ? 8 : 2;
      digits = digits.substr(2);
    }
    std::int64_t x = 0;
    const auto r = std::from_chars(digits.data(), digits.data() + digits.size(), x, base);
    if (r.ec != std::errc::result_out_of_range) return "";
    std::ostringstream os;
    os << "the integer " << t << " does not fit in 64 bits (at most 9223372036854775807 in size)";
    if (base == 10) os << "; a float (" << std::strtod(t.c_str(), nullptr) << ") can hold it";
    return os.str();
  }
  if (v.is_floating()) {
    if (t.find("inf") != std::string::npos || t.find("nan") != std::string::npos) return "";
    errno = 0;
    const double x = std::strtod(t.c_str(), nullptr);
    if (std::isinf(x)) return "the number " + t + " is beyond the range of a double (at most 1.8e308 in size)";
    if (x != 0 && std::fabs(x) < DBL_MIN)
      return "the number " + t + " is below the smallest normal double (2.2e-308 in size); write 0 if it is 0";
    if (x == 0 && errno == ERANGE) return "the number " + t + " is below the smallest double (it would be read as 0)";
  }
  return "";
}

/// Every number of a parsed tree, as written, checked (bad_number); `where` names a path.
template <class Where>
void check_numbers(const Toml& v, const std::string& path, const Where& where) {
  if (v.is_table()) {
    for (const auto& kv : v.as_table()) check_numbers(kv.second, path.empty() ? kv.first : path + "." + kv.first, where);
  } else if (v.is_array()) {
    const auto& a = v.as_array();
    for (std::size_t k = 0; k < a.size(); ++k) check_numbers(a[k], path + "[" + std::to_string(k) + "]", where);
  } else {
    const std::string bad = bad_number(v);
    if (!bad.empty()) throw DeckError(where(path) + ": key '" + path + "': " + bad);
  }
}

/// "a[3]" -> ("a", 3); -1 where the part has no index.
long index_of(const std::string& part, std::string& name) {
  name = part;
  if (part.size() < 4 || part.back() != ']') return -1;
  const auto open = part.rfind('[');
  if (open == std::string::npos || open == 0) return -1;
  long k = 0;
  const auto r = std::from_chars(part.data() + open + 1, part.data() + part.size() - 1, k);
  if (r.ec != std::errc() || r.ptr != part.data() + part.size() - 1 || k < 0) return -1;
  name = part.substr(0, open);
  return k;
}

bool starts_with(const std::string& s, const std::string& prefix) { return s.compare(0, prefix.size(), prefix) == 0; }

/// The dotted path one level up ("a.b[2]" -> "a.b", "a.b" -> "a", "a" -> "").
std::string parent_path(const std::string& p) {
  if (!p.empty() && p.back() == ']') {
    const auto open = p.rfind('[');
    if (open != std::string::npos) return p.substr(0, open);
  }
  const auto dot = p.rfind('.');
  return dot == std::string::npos ? "" : p.substr(0, dot);
}
}  // namespace

Deck Deck::parse_string(const std::string& text, const std::string& name, const std::vector<std::string>& overrides) {
  Deck d;
  d.file = name;
  std::istringstream is(text);
  try {
    d.root = toml::parse<toml::discard_comments, std::map, std::vector>(is, name);
  } catch (const toml::syntax_error& e) {
    throw DeckError(name + ": TOML syntax error:\n" + short_syntax_error(e.what()));
  } catch (const std::exception& e) {
    throw DeckError(name + ": cannot parse: " + e.what());
  }
  check_numbers(d.root, "", [&](const std::string& p) { return d.where(p); });
  for (const auto& o : overrides) {
    const auto eq = o.find('=');
    if (eq == std::string::npos || eq == 0)
      throw DeckError("--set " + o + ": expected KEY=VALUE with a dotted KEY, e.g. bending.speed=0.02");
    d.set(o.substr(0, eq), o.substr(eq + 1));
  }
  return d;
}

std::string read_text_file(const std::string& path, const std::string& what) {
  std::error_code ec;
  if (std::filesystem::is_directory(path, ec)) throw DeckError(path + ": is a directory, not a " + what);
  std::ifstream in(path, std::ios::binary);
  if (!in) throw DeckError(path + ": cannot open the " + what);
  std::stringstream ss;
  ss << in.rdbuf();
  if (in.bad()) throw DeckError(path + ": cannot read the " + what);
  return ss.str();
}

Deck Deck::load(const std::string& path, const std::vector<std::string>& overrides) {
  return parse_string(read_text_file(path, "deck file"), path, overrides);
}

void Deck::set_value(const std::string& dotted, const Toml& value) {
  const auto parts = split_path(dotted);
  Toml* cur = &root;
  for (std::size_t k = 0; k + 1 < parts.size(); ++k) {
    auto& tab = cur->as_table();
    auto it = tab.find(parts[k]);
    if (it == tab.end()) it = tab.emplace(parts[k], Toml(Toml::table_type{})).first;
    if (!it->second.is_table())
      throw DeckError("--set " + dotted + ": '" + parts[k] + "' is not a table");
    cur = &it->second;
  }
  cur->as_table()[parts.back()] = value;
}

void Deck::set(const std::string& dotted, const std::string& value_text) {
  const Toml v = parse_value_text(dotted, value_text);
  check_numbers(v, dotted, [](const std::string& p) { return "command line --set " + p; });
  set_value(dotted, v);
  overridden[dotted] = value_text;
}

const Toml* Deck::find(const std::string& dotted) const {
  const Toml* cur = &root;
  std::vector<std::string> parts(1);
  for (char c : dotted) {
    if (c == '.') parts.emplace_back();
    else parts.back() += c;
  }
  for (const auto& p : parts) {
    if (!cur->is_table()) return nullptr;
    const auto& tab = cur->as_table();
    auto it = tab.find(p);
    if (it != tab.end()) { cur = &it->second; continue; }
    std::string name;
    const long k = index_of(p, name);   // an element of an array of tables: "blocks[0]"
    it = tab.find(name);
    if (k < 0 || it == tab.end() || !it->second.is_array() || static_cast<std::size_t>(k) >= it->second.as_array().size())
      return nullptr;
    cur = &it->second.as_array()[static_cast<std::size_t>(k)];
  }
  return cur;
}

std::string Deck::where(const std::string& dotted) const {
  // the command line, where a --set gave the key or made its table
  for (const auto& kv : overridden)
    if (kv.first == dotted || starts_with(kv.first, dotted + ".")) return "command line --set " + kv.first;
  // else the line of the key, or of the nearest table above it that the file holds (a table
  // a --set made holds none: that --set)
  for (std::string p = dotted;; p = parent_path(p)) {
    const Toml* v = p.empty() ? &root : find(p);
    if (v && has_location(*v)) return file + ":" + std::to_string(v->location().line());
    if (p.empty()) break;
    for (const auto& kv : overridden)
      if (starts_with(kv.first, p + ".")) return "command line --set " + kv.first;
  }
  return file;
}

void Deck::fail_at(const std::string& dotted, const std::string& expected) const {
  throw DeckError(where(dotted) + ": key '" + dotted + "': " + expected);
}

std::string Deck::text() const {
  std::ostringstream os;
  os << std::setprecision(17) << root;
  return os.str();
}

namespace {
std::vector<KeyUse>* key_sink = nullptr;

/// A table's path with its names made general: materials.NAME, templates.NAME,
/// contacts.A-B and bonds.A-B, and [] for an array's index.
std::string general_table(const std::string& path) {
  std::vector<std::string> parts;
  std::string cur;
  for (char c : path + ".") {
    if (c != '.') { cur += c; continue; }
    const auto br = cur.find('[');
    if (br != std::string::npos) cur = cur.substr(0, br) + "[]";
    parts.push_back(cur);
    cur.clear();
  }
  if (path.empty()) return "";
  if (parts.size() >= 2 && (parts[0] == "materials" || parts[0] == "templates")) parts[1] = "NAME";
  if (parts.size() >= 2 && (parts[0] == "contacts" || parts[0] == "bonds") &&
      (parts[1].find('-') != std::string::npos || (parts[0] == "contacts" && parts[1] == "default")))
    parts[1] = "A-B";  // [contacts.default] takes a pair's keys
  std::string out;
  for (const auto& p : parts) out += (out.empty() ? "" : ".") + p;
  return out;
}
}  // namespace

void record_keys(std::vector<KeyUse>* sink) { key_sink = sink; }

void Section::note(const std::string& key, const std::string& kind, const std::string& def,
                   const std::string& range) const {
  if (!key_sink) return;
  const std::string full = general_table(path_.empty() ? key : path_ + "." + key);
  const auto dot = full.rfind('.');
  if (dot == std::string::npos) key_sink->push_back({"", full, kind, def, range});
  else key_sink->push_back({full.substr(0, dot), full.substr(dot + 1), kind, def, range});
}

Section::Section(Deck& deck, Toml& table, std::string path) : deck_(&deck), table_(&table), path_(std::move(path)) {}

std::string Section::where(const std::string& key) const {
  const std::string full = path_.empty() ? key : path_ + "." + key;
  const bool reached = (path_.empty() ? &deck_->root : deck_->find(path_)) == table_;
  const std::string w = reached ? deck_->where(full) : deck_->file;
  if (starts_with(w, "command line")) return w;
  // the key's own line, or its table's (a quoted key with dots in it is no dotted path)
  const Toml* v = get(key);
  if (v && has_location(*v)) return deck_->file + ":" + std::to_string(v->location().line());
  if (has_location(*table_)) return deck_->file + ":" + std::to_string(table_->location().line());
  return w;
}

void Section::fail(const std::string& key, const std::string& expected) const {
  const std::string full = path_.empty() ? key : path_ + "." + key;
  throw DeckError(where(key) + ": key '" + full + "': " + expected);
}

const Toml* Section::get(const std::string& key) const {
  if (!table_->is_table()) return nullptr;
  const auto& t = table_->as_table();
  auto it = t.find(key);
  return it == t.end() ? nullptr : &it->second;
}

bool Section::has(const std::string& key) const {
  note(key, "probe", "", "");  // a key read only where present is optional
  return get(key) != nullptr;
}

std::string show(const Toml& v) {
  std::ostringstream os;
  os << v;
  std::string s = os.str();
  if (s.size() > 60) s = s.substr(0, 57) + "...";
  return s;
}

double Section::number(const std::string& key, Range r) {
  note(key, "number", "", r.describe());
  return read_number(key, r);
}

double Section::read_number(const std::string& key, Range r) {
  used_.push_back(key);
  const Toml* v = get(key);
  if (!v) fail(key, "missing; expected " + r.describe());
  double x = 0;
  if (v->is_floating()) x = v->as_floating();
  else if (v->is_integer()) x = static_cast<double>(v->as_integer());
  else fail(key, "expected " + r.describe() + ", got " + show(*v));
  if (!r.contains(x)) {
    std::ostringstream os;
    os << "expected " << r.describe() << ", got " << x;
    fail(key, os.str());
  }
  return x;
}

double Section::number(const std::string& key, double def, Range r) {
  note(key, "number", show(Toml(def)), r.describe());
  if (!has(key)) {
    table_->as_table()[key] = Toml(def);
    used_.push_back(key);
    return def;
  }
  return read_number(key, r);
}

long Section::integer(const std::string& key, long def, long lo, long hi) {
  note(key, "integer", std::to_string(def), "an integer in [" + std::to_string(lo) + ", " + std::to_string(hi) + "]");
  used_.push_back(key);
  const Toml* v = get(key);
  if (!v) { table_->as_table()[key] = Toml(static_cast<toml::integer>(def)); return def; }
  if (!v->is_integer()) fail(key, "expected an integer in [" + std::to_string(lo) + ", " + std::to_string(hi) + "], got " + show(*v));
  const long x = static_cast<long>(v->as_integer());
  if (x < lo || x > hi) fail(key, "expected an integer in [" + std::to_string(lo) + ", " + std::to_string(hi) + "], got " + std::to_string(x));
  return x;
}

bool Section::flag(const std::string& key, bool def) {
  note(key, "boolean", def ? "true" : "false", "true or false");
  used_.push_back(key);
  const Toml* v = get(key);
  if (!v) { table_->as_table()[key] = Toml(def); return def; }
  if (!v->is_boolean()) fail(key, "expected true or false, got " + show(*v));
  return v->as_boolean();
}

std::string Section::text(const std::string& key) {
  note(key, "string", "", "a string");
  used_.push_back(key);
  const Toml* v = get(key);
  if (!v) fail(key, "missing; expected a string");
  if (!v->is_string()) fail(key, "expected a string, got " + show(*v));
  return v->as_string().str;
}

std::string Section::text(const std::string& key, const std::string& def, const std::vector<std::string>& choices) {
  {
    std::string c;
    for (const auto& x : choices) c += (c.empty() ? "one of \"" : ", \"") + x + "\"";
    note(key, "string", "\"" + def + "\"", choices.empty() ? "a string" : c);
  }
  used_.push_back(key);
  const Toml* v = get(key);
  std::string s = def;
  if (!v) { table_->as_table()[key] = Toml(def); }
  else if (!v->is_string()) fail(key, "expected a string, got " + show(*v));
  else s = v->as_string().str;
  if (!choices.empty() && std::find(choices.begin(), choices.end(), s) == choices.end()) {
    std::string c;
    for (const auto& x : choices) c += (c.empty() ? "" : ", ") + ("\"" + x + "\"");
    fail(key, "expected one of " + c + ", got \"" + s + "\"");
  }
  return s;
}

std::vector<double> Section::numbers(const std::string& key, std::size_t nmin, std::size_t nmax) {
  note(key, "array", "", nmin == nmax ? std::to_string(nmin) + " numbers"
                                      : std::to_string(nmin) + " to " + std::to_string(nmax) + " numbers");
  return read_numbers(key, nmin, nmax);
}

std::vector<double> Section::read_numbers(const std::string& key, std::size_t nmin, std::size_t nmax) {
  used_.push_back(key);
  const Toml* v = get(key);
  auto expect = [&]() {
    return nmin == nmax ? "an array of " + std::to_string(nmin) + " numbers"
                        : "an array of " + std::to_string(nmin) + " to " + std::to_string(nmax) + " numbers";
  };
  if (!v) fail(key, "missing; expected " + expect());
  if (!v->is_array()) fail(key, "expected " + expect() + ", got " + show(*v));
  std::vector<double> out;
  for (const auto& e : v->as_array()) {
    if (e.is_floating()) out.push_back(e.as_floating());
    else if (e.is_integer()) out.push_back(static_cast<double>(e.as_integer()));
    else fail(key, "expected " + expect() + ", got " + show(*v));
  }
  if (out.size() < nmin || out.size() > nmax) fail(key, "expected " + expect() + ", got " + show(*v));
  for (double x : out)
    if (!(x == x) || x > 1e308 || x < -1e308) fail(key, "expected finite numbers, got " + show(*v));
  return out;
}

math::Vec3 Section::vec3(const std::string& key) {
  note(key, "vector", "", "3 numbers");
  const auto a = read_numbers(key, 3, 3);
  return {a[0], a[1], a[2]};
}

math::Vec3 Section::vec3(const std::string& key, math::Vec3 def) {
  note(key, "vector", "[" + show(Toml(def.x)) + ", " + show(Toml(def.y)) + ", " + show(Toml(def.z)) + "]", "3 numbers");
  if (!has(key)) {
    used_.push_back(key);
    table_->as_table()[key] = Toml(Toml::array_type{Toml(def.x), Toml(def.y), Toml(def.z)});
    return def;
  }
  const auto a = read_numbers(key, 3, 3);
  return {a[0], a[1], a[2]};
}

Section Section::sub(const std::string& key) {
  note(key, "table", "", "");
  used_.push_back(key);
  auto& t = table_->as_table();
  auto it = t.find(key);
  if (it == t.end()) it = t.emplace(key, Toml(Toml::table_type{})).first;
  if (!it->second.is_table()) fail(key, "expected a table, got " + show(it->second));
  return Section(*deck_, it->second, path_.empty() ? key : path_ + "." + key);
}

std::vector<std::string> Section::keys() const {
  std::vector<std::string> k;
  if (table_->is_table())
    for (const auto& kv : table_->as_table()) k.push_back(kv.first);
  return k;
}

std::vector<Section> Section::tables(const std::string& key) {
  note(key, "tables", "", "");
  used_.push_back(key);
  std::vector<Section> out;
  auto& t = table_->as_table();
  auto it = t.find(key);
  if (it == t.end()) return out;
  if (!it->second.is_array()) fail(key, "expected an array of tables ([[" + key + "]]), got " + show(it->second));
  auto& arr = it->second.as_array();
  for (std::size_t k = 0; k < arr.size(); ++k) {
    if (!arr[k].is_table()) fail(key, "expected an array of tables ([[" + key + "]])");
    out.emplace_back(*deck_, arr[k], (path_.empty() ? key : path_ + "." + key) + "[" + std::to_string(k) + "]");
  }
  return out;
}

void Section::done() const {
  if (!table_->is_table()) return;
  std::vector<std::string> known = used_;
  std::sort(known.begin(), known.end());
  known.erase(std::unique(known.begin(), known.end()), known.end());
  for (const auto& kv : table_->as_table()) {
    if (std::find(known.begin(), known.end(), kv.first) == known.end()) {
      std::string list;
      for (const auto& k : known) list += (list.empty() ? "" : ", ") + k;
      const std::string full = path_.empty() ? kv.first : path_ + "." + kv.first;
      std::ostringstream os;
      os << where(kv.first) << ": unknown key '" << full << "'";
      if (!list.empty()) os << " (expected one of: " << list << ")";
      throw DeckError(os.str());
    }
  }
}

std::string deck_relative(Section& s, const Deck& deck, const std::string& key) {
  std::filesystem::path path(s.text(key));
  if (path.is_relative()) path = std::filesystem::path(deck.file).parent_path() / path;
  return path.lexically_normal().string();
}

}  // namespace culm
