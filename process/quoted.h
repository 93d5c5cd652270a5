// Bytes that came from a file or off the network, made fit for a log line or an error message.
#ifndef MARLA_PROCESS_QUOTED_H_
#define MARLA_PROCESS_QUOTED_H_

#include <cstddef>
#include <string>
#include <string_view>

namespace marla {

// `bytes` quoted for a message: at most `max_bytes` of it, printable ASCII as is, '"' and '\'
// escaped, everything else as \xNN, and "..." when cut. A terminal escape or a NUL in a hostile
// file stays text.
std::string Quoted(std::string_view bytes, size_t max_bytes = 64);

// The same without the quotes, '"' and '\' as they are: for a message that is text already but
// may carry such bytes (a parser's error naming the token it met).
std::string Printable(std::string_view bytes, size_t max_bytes = 200);

}  // namespace marla

#endif  // MARLA_PROCESS_QUOTED_H_
