#include "process/quoted.h"

#include <cstdio>

namespace marla {
namespace {

std::string Escaped(std::string_view bytes, size_t max_bytes, bool escape_quotes) {
  std::string out;
  for (size_t i = 0; i < bytes.size() && i < max_bytes; ++i) {
    const auto c = static_cast<unsigned char>(bytes[i]);
    if (escape_quotes && (c == '"' || c == '\\')) {
      out += '\\';
      out += static_cast<char>(c);
    } else if (c >= 0x20 && c < 0x7F) {
      out += static_cast<char>(c);
    } else {
      char hex[5];
      std::snprintf(hex, sizeof hex, "\\x%02X", c);
      out += hex;
    }
  }
  if (bytes.size() > max_bytes) out += "...";
  return out;
}

}  // namespace

std::string Quoted(std::string_view bytes, size_t max_bytes) {
  std::string out(1, '"');
  out += Escaped(bytes, max_bytes, /*escape_quotes=*/true);
  out += '"';
  return out;
}

std::string Printable(std::string_view bytes, size_t max_bytes) {
  return Escaped(bytes, max_bytes, /*escape_quotes=*/false);
}

}  // namespace marla
