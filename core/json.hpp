#pragma once
/// \file json.hpp
/// A one-line JSON object writer for `--json` summaries (flat keys; numbers, strings,
/// nested objects and number arrays).
#include <cmath>
#include <cstdio>
#include <sstream>
#include <string>
#include <vector>

namespace culm {

class Json {
 public:
  Json& num(const std::string& k, double v) {
    key(k);
    if (std::isfinite(v)) {
      char b[64];
      std::snprintf(b, sizeof b, "%.17g", v);
      os_ << b;
    } else {
      os_ << "null";
    }
    return *this;
  }
  template <class I, class = std::enable_if_t<std::is_integral<I>::value>>
  Json& num(const std::string& k, I v) { key(k); os_ << v; return *this; }
  Json& str(const std::string& k, const std::string& v) { key(k); os_ << quote(v); return *this; }
  Json& boolean(const std::string& k, bool v) { key(k); os_ << (v ? "true" : "false"); return *this; }
  Json& obj(const std::string& k, const Json& v) { key(k); os_ << v.line(); return *this; }
  Json& strs(const std::string& k, const std::vector<std::string>& v) {
    key(k);
    os_ << "[";
    for (std::size_t i = 0; i < v.size(); ++i) os_ << (i ? "," : "") << quote(v[i]);
    os_ << "]";
    return *this;
  }
  Json& nums(const std::string& k, const std::vector<double>& v) {
    key(k);
    os_ << "[";
    for (std::size_t i = 0; i < v.size(); ++i) {
      char b[64] = "null";
      if (std::isfinite(v[i])) std::snprintf(b, sizeof b, "%.17g", v[i]);
      os_ << (i ? "," : "") << b;
    }
    os_ << "]";
    return *this;
  }
  std::string line() const { return "{" + os_.str() + "}"; }
  static std::string quote(const std::string& s) {
    std::string o = "\"";
    for (char c : s) {
      switch (c) {
        case '"': o += "\\\""; break;
        case '\\': o += "\\\\"; break;
        case '\n': o += "\\n"; break;
        case '\t': o += "\\t"; break;
        case '\r': o += "\\r"; break;
        default:
          if (static_cast<unsigned char>(c) < 0x20) { char b[8]; std::snprintf(b, sizeof b, "\\u%04x", c); o += b; }
          else o += c;
      }
    }
    return o + "\"";
  }
 private:
  void key(const std::string& k) { os_ << (first_ ? "" : ",") << quote(k) << ":"; first_ = false; }
  std::ostringstream os_;
  bool first_ = true;
};

}  // namespace culm
