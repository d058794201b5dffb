#pragma once
/// \file deck.hpp
/// TOML decks: loading with a well-kept parser (toml11), --set overrides by dotted path,
/// and checked access. Every read names its key; a missing required key, a wrong type, a
/// value out of its physical range or an unknown key is a DeckError naming the file, the
/// line, the key and what was expected (exit code 2). Defaults are written back into the
/// tree, so the tree becomes the resolved deck that output files store.
#include <map>
#include <stdexcept>
#include <string>
#include <vector>

#include <toml.hpp>

#include "backends/math.hpp"

namespace culm {

using Toml = toml::basic_value<toml::discard_comments, std::map, std::vector>;

/// A TOML value as written in a deck, cut to 60 characters, for error messages.
std::string show(const Toml& v);

/// The whole text of a file the user named (`what`: "deck file", "design table", ...): a
/// DeckError when it is missing, is a directory or cannot be read.
std::string read_text_file(const std::string& path, const std::string& what);

/// Bad input: the message names file, line, key and what was expected.
struct DeckError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

/// A closed or open interval a number must lie in.
struct Range {
  double lo = -1e308, hi = 1e308;
  bool lo_open = false, hi_open = false;
  static Range any() { return {}; }
  static Range positive() { return {0, 1e308, true, false}; }
  static Range nonnegative() { return {0, 1e308, false, false}; }
  static Range open(double a, double b) { return {a, b, true, true}; }
  static Range closed(double a, double b) { return {a, b, false, false}; }
  static Range open_closed(double a, double b) { return {a, b, true, false}; }
  bool contains(double v) const;
  std::string describe() const;
};

/// One key a reader asked for, as the validator sees it: the deck schema that `culm keys`
/// prints and docs/deck-keys.md holds. `table` is the key's table with its names made
/// general (materials.NAME, contacts.A-B, blocks[]).
struct KeyUse {
  std::string table, key, kind, def, range;
};
/// While a sink is set, every read of a Section appends what it asked for (nullptr: off).
void record_keys(std::vector<KeyUse>* sink);

class Deck {
 public:
  /// Parse a file and apply KEY=VALUE overrides (VALUE is TOML; a bare word is a string).
  static Deck load(const std::string& path, const std::vector<std::string>& overrides = {});
  static Deck parse_string(const std::string& text, const std::string& name,
                           const std::vector<std::string>& overrides = {});
  /// Set one dotted path (creating tables) to a TOML value given as text (one line).
  void set(const std::string& dotted, const std::string& value_text);
  void set_value(const std::string& dotted, const Toml& value);
  /// The value at a dotted path ("a.b", "blocks[0].count"), or nullptr.
  const Toml* find(const std::string& dotted) const;
  /// Where a dotted path comes from, for messages: "command line --set KEY" where a --set
  /// gave it or made the table it is in, else "FILE:LINE" of the key or of the nearest
  /// table above it that the file holds.
  std::string where(const std::string& dotted) const;
  /// Error at any key of the deck: "WHERE: key 'a.b': expected".
  [[noreturn]] void fail_at(const std::string& dotted, const std::string& expected) const;
  /// The resolved deck as TOML text.
  std::string text() const;

  Toml root;
  std::string file;
  std::map<std::string, std::string> overridden;  ///< dotted path -> "--set" text
};

/// Checked view of one table of a deck.
class Section {
 public:
  Section(Deck& deck, Toml& table, std::string path);
  const std::string& path() const { return path_; }
  bool has(const std::string& key) const;
  /// Optional number with default (written back); an integer is accepted.
  double number(const std::string& key, double def, Range r = Range::any());
  /// Required number.
  double number(const std::string& key, Range r);
  long integer(const std::string& key, long def, long lo, long hi);
  bool flag(const std::string& key, bool def);
  std::string text(const std::string& key, const std::string& def, const std::vector<std::string>& choices = {});
  std::string text(const std::string& key);  ///< required string
  math::Vec3 vec3(const std::string& key, math::Vec3 def);
  math::Vec3 vec3(const std::string& key);   ///< required
  std::vector<double> numbers(const std::string& key, std::size_t count_min, std::size_t count_max);
  /// Sub-table (created empty if missing).
  Section sub(const std::string& key);
  /// Keys of this table, in order.
  std::vector<std::string> keys() const;
  /// Array of tables (empty if missing).
  std::vector<Section> tables(const std::string& key);
  /// Mark a key as known without reading it here (a table read elsewhere, or a key its
  /// caller parses itself: then `kind` and `def` say what it takes, for `culm keys`).
  void accept(const std::string& key, const std::string& kind = "table", const std::string& def = "optional") {
    note(key, kind, def, "");
    used_.push_back(key);
  }
  /// Unknown keys are errors.
  void done() const;
  /// Error at a key of this section.
  [[noreturn]] void fail(const std::string& key, const std::string& expected) const;
  std::string where(const std::string& key) const;

 private:
  const Toml* get(const std::string& key) const;
  double read_number(const std::string& key, Range r);
  std::vector<double> read_numbers(const std::string& key, std::size_t count_min, std::size_t count_max);
  void note(const std::string& key, const std::string& kind, const std::string& def, const std::string& range) const;
  Deck* deck_;
  Toml* table_;
  std::string path_;
  std::vector<std::string> used_;
};

/// The file named at `key` of s, relative to the deck's folder where it is a relative path.
std::string deck_relative(Section& s, const Deck& deck, const std::string& key);

}  // namespace culm
