#include "process/checkpoint_file.h"

#include <fcntl.h>
#include <unistd.h>
#include <zlib.h>

#include <algorithm>
#include <cerrno>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <optional>
#include <sstream>
#include <string_view>
#include <vector>

namespace marla {
namespace {

[[noreturn]] void FailErrno(const std::string& what, const std::string& path) {
  throw CheckpointError(what + " " + path + ": " + std::strerror(errno));
}

constexpr int32_t kChecksummedFormat = 2;
// Checkpoint.checksum (field 16, fixed32): its tag as a varint, then 4 bytes little-endian.
constexpr char kChecksumTag[] = {static_cast<char>(0x85), 0x01};
constexpr size_t kTrailerBytes = sizeof kChecksumTag + 4;

// zlib's CRC-32: well kept, in every Debian system, and it detects every burst of up to 32
// flipped bits.
uint32_t Crc32(std::string_view bytes) {
  uLong crc = crc32(0L, Z_NULL, 0);
  while (!bytes.empty()) {
    const uInt chunk = static_cast<uInt>(std::min<size_t>(bytes.size(), 1u << 30));
    crc = crc32(crc, reinterpret_cast<const Bytef*>(bytes.data()), chunk);
    bytes.remove_prefix(chunk);
  }
  return static_cast<uint32_t>(crc);
}

}  // namespace

void WriteFileAtomically(const std::string& path, const std::string& bytes) {
  const std::string tmp = path + ".tmp." + std::to_string(::getpid());
  const int fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (fd < 0) FailErrno("cannot create", tmp);
  size_t done = 0;
  while (done < bytes.size()) {
    const ssize_t n = ::write(fd, bytes.data() + done, bytes.size() - done);
    if (n < 0) {
      if (errno == EINTR) continue;
      const int saved = errno;
      ::close(fd);
      ::unlink(tmp.c_str());
      errno = saved;
      FailErrno("cannot write", tmp);
    }
    done += static_cast<size_t>(n);
  }
  if (::fsync(fd) != 0) {
    const int saved = errno;
    ::close(fd);
    ::unlink(tmp.c_str());
    errno = saved;
    FailErrno("cannot fsync", tmp);
  }
  ::close(fd);
  if (::rename(tmp.c_str(), path.c_str()) != 0) {
    const int saved = errno;
    ::unlink(tmp.c_str());
    errno = saved;
    FailErrno("cannot rename onto", path);
  }
  const std::string dir = std::filesystem::path(path).parent_path().string();
  const int dfd = ::open(dir.empty() ? "." : dir.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  if (dfd >= 0) {
    ::fsync(dfd);
    ::close(dfd);
  }
}

void WriteCheckpoint(const std::string& path, const Checkpoint& checkpoint) {
  Checkpoint body = checkpoint;
  body.set_format_version(kChecksummedFormat);
  body.clear_checksum();
  std::string bytes;
  if (!body.SerializeToString(&bytes)) throw CheckpointError("cannot serialise checkpoint for " + path);
  const uint32_t crc = Crc32(bytes);
  bytes.append(kChecksumTag, sizeof kChecksumTag);
  for (int b = 0; b < 4; ++b) bytes.push_back(static_cast<char>(crc >> (8 * b)));
  WriteFileAtomically(path, bytes);
}

Checkpoint ReadCheckpoint(const std::string& path) {
  std::error_code ec;
  const auto size = std::filesystem::file_size(path, ec);
  if (ec) throw CheckpointError("cannot read checkpoint " + path + ": " + ec.message());
  if (size > kMaxCheckpointBytes) throw CheckpointError("checkpoint " + path + " is too large");
  std::ifstream in(path, std::ios::binary);
  std::ostringstream bytes;
  bytes << in.rdbuf();
  const std::string text = bytes.str();
  Checkpoint checkpoint;
  if (!in || !checkpoint.ParseFromString(text) || !checkpoint.has_actor() || !checkpoint.has_config()) {
    throw CheckpointError("checkpoint " + path + " is corrupt or not a MARLA checkpoint");
  }
  if (checkpoint.format_version() != 1 && checkpoint.format_version() != kChecksummedFormat) {
    throw CheckpointError("checkpoint " + path + " has format version " + std::to_string(checkpoint.format_version()) +
                          ", this build reads 1 and 2");
  }
  // Two marks say a checksum is there, the version and the trailing field's tag, so no single
  // flipped bit can make a checksummed file pass for an older one without it.
  const bool tagged = text.size() >= kTrailerBytes && text.compare(text.size() - kTrailerBytes, sizeof kChecksumTag,
                                                                   kChecksumTag, sizeof kChecksumTag) == 0;
  if (tagged || checkpoint.format_version() == kChecksummedFormat) {
    if (!tagged || checkpoint.format_version() != kChecksummedFormat || !checkpoint.has_checksum() ||
        Crc32(std::string_view(text).substr(0, text.size() - kTrailerBytes)) != checkpoint.checksum()) {
      throw CheckpointError("checkpoint " + path +
                            " is corrupt: its bytes do not match its checksum (a damaged copy or disk?)");
    }
  }
  // Written before ppo.actor existed, when every actor was an MLP: say so, so that resuming
  // under today's default (the equivariant actor) rebuilds the network the file holds.
  if (!checkpoint.config().ppo().has_actor()) {
    checkpoint.mutable_config()->mutable_ppo()->set_actor(
        checkpoint.actor().kind() == PERMUTATION_EQUIVARIANT ? PERMUTATION_EQUIVARIANT : MLP);
  }
  return checkpoint;
}

std::vector<std::string> PeriodicCheckpointFiles(const std::string& run_dir) {
  namespace fs = std::filesystem;
  std::vector<std::string> files;
  std::error_code ec;
  for (const auto& entry : fs::directory_iterator(fs::path(run_dir) / "checkpoints", ec)) {
    if (entry.path().filename().string().rfind("ckpt-", 0) == 0 && entry.path().extension() == ".ckpt") {
      files.push_back(entry.path().string());
    }
  }
  std::sort(files.begin(), files.end());
  return files;
}

std::string ResolveCheckpointPath(const std::string& path) {
  namespace fs = std::filesystem;
  std::error_code ec;
  if (!fs::is_directory(path, ec)) {
    if (!fs::exists(path, ec)) throw CheckpointError("no checkpoint at " + path);
    return path;
  }
  const fs::path final_path = fs::path(path) / "final.ckpt";
  if (fs::exists(final_path, ec)) return final_path.string();
  const std::vector<std::string> periodic = PeriodicCheckpointFiles(path);
  if (periodic.empty())
    throw CheckpointError("run directory " + path + " has no checkpoint (final.ckpt or checkpoints/)");
  return periodic.back();
}

Checkpoint ReadLatestCheckpoint(const std::string& run_dir, std::string* path_out, std::string* skipped) {
  namespace fs = std::filesystem;
  std::vector<fs::path> candidates{fs::path(run_dir) / "final.ckpt"};
  for (const std::string& file : PeriodicCheckpointFiles(run_dir)) candidates.emplace_back(file);
  std::error_code ec;
  std::optional<Checkpoint> best;
  for (const auto& candidate : candidates) {
    if (!fs::exists(candidate, ec)) continue;
    try {
      Checkpoint checkpoint = ReadCheckpoint(candidate.string());
      if (!best || checkpoint.updates() > best->updates()) {
        best = std::move(checkpoint);
        if (path_out) *path_out = candidate.string();
      }
    } catch (const CheckpointError& e) {
      if (skipped) *skipped += std::string(skipped->empty() ? "" : "; ") + e.what();
    }
  }
  if (!best)
    throw CheckpointError("run directory " + run_dir + " has no readable checkpoint (final.ckpt or checkpoints/)");
  return *std::move(best);
}

}  // namespace marla
