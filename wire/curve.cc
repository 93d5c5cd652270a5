#include "wire/curve.h"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <vector>

#ifndef ZMQ_ZAP_ENFORCE_DOMAIN
#define ZMQ_ZAP_ENFORCE_DOMAIN 93  // a draft name in zmq.h; libzmq 4.3.4 implements it
#endif

namespace marla {
namespace {

constexpr size_t kZ85KeyLength = 40;

bool IsZ85Key(const std::string& key) {
  if (key.size() != kZ85KeyLength) return false;
  uint8_t decoded[32];
  return zmq_z85_decode(decoded, key.c_str()) != nullptr;
}

std::string ReadKeyFile(const std::string& path, const char* what) {
  std::ifstream in(path);
  if (!in) throw KeyError(std::string(what) + " key file " + path + ": cannot read it: " + std::strerror(errno));
  std::string key;
  std::getline(in, key);
  while (!key.empty() && (key.back() == '\r' || key.back() == ' ')) key.pop_back();
  if (!IsZ85Key(key)) {
    throw KeyError(std::string(what) + " key file " + path + ": not a Z85 CURVE key (want 40 characters, got " +
                   std::to_string(key.size()) + "); make one with `marla keygen`");
  }
  return key;
}

void WriteNew(const std::string& path, const std::string& text, mode_t mode) {
  const int fd = ::open(path.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, mode);
  if (fd < 0) throw KeyError("cannot create " + path + ": " + std::strerror(errno));
  const bool ok = ::write(fd, text.data(), text.size()) == static_cast<ssize_t>(text.size()) && ::fsync(fd) == 0;
  ::close(fd);
  if (!ok) throw KeyError("cannot write " + path + ": " + std::strerror(errno));
}

std::string Z85Of(const uint8_t* key32) {
  char z85[kZ85KeyLength + 1];
  zmq_z85_encode(z85, key32, 32);
  return z85;
}

}  // namespace

void WriteKeyPair(const std::string& path) {
  char pub[kZ85KeyLength + 1], sec[kZ85KeyLength + 1];
  if (zmq_curve_keypair(pub, sec) != 0) throw KeyError("this libzmq cannot make CURVE keys (built without CURVE?)");
  for (const char* ext : {".public", ".secret"}) {
    if (std::filesystem::exists(path + ext)) throw KeyError(path + ext + " exists; not overwriting a key");
  }
  WriteNew(path + ".secret", std::string(sec) + "\n", 0600);
  WriteNew(path + ".public", std::string(pub) + "\n", 0644);
}

std::string ReadPublicKey(const std::string& path) { return ReadKeyFile(path, "public"); }

std::string ReadSecretKey(const std::string& path) {
  struct stat st {};
  if (::stat(path.c_str(), &st) != 0) {
    throw KeyError("secret key file " + path + ": cannot read it: " + std::strerror(errno));
  }
  // Others may not read or write it; the group may read (Kubernetes mounts secrets for a
  // non-root user as 0440 with the pod's fsGroup) but not write.
  if (st.st_mode & 027) {
    char mode[8];
    std::snprintf(mode, sizeof mode, "%04o", static_cast<unsigned>(st.st_mode & 07777));
    throw KeyError("secret key file " + path + " is readable by others (mode " + mode + "): run chmod 600 " + path);
  }
  return ReadKeyFile(path, "secret");
}

std::string PublicKeyOf(const std::string& secret_z85) {
  char pub[kZ85KeyLength + 1];
  if (zmq_curve_public(pub, secret_z85.c_str()) != 0) throw KeyError("not a CURVE secret key");
  return pub;
}

std::set<std::string> ReadAllowList(const std::string& dir) {
  std::set<std::string> keys;
  std::error_code ec;
  for (const auto& entry : std::filesystem::directory_iterator(dir, ec)) {
    if (entry.path().extension() == ".public") keys.insert(ReadPublicKey(entry.path().string()));
  }
  if (ec) throw KeyError("allow-list directory " + dir + ": " + ec.message());
  if (keys.empty()) throw KeyError("allow-list directory " + dir + " has no *.public key files");
  return keys;
}

void MakeCurveServer(zmq::socket_t& socket, const std::string& secret_z85) {
  socket.set(zmq::sockopt::curve_server, true);
  socket.set(zmq::sockopt::curve_secretkey, secret_z85);
  socket.set(zmq::sockopt::zap_domain, kZapDomain);
  const int enforce = 1;
  if (zmq_setsockopt(socket.handle(), ZMQ_ZAP_ENFORCE_DOMAIN, &enforce, sizeof enforce) != 0) {
    throw KeyError("this libzmq cannot enforce ZAP domains; refusing to run a CURVE server that would fail open");
  }
}

void MakeCurveClient(zmq::socket_t& socket, const std::string& secret_z85, const std::string& server_public_z85) {
  socket.set(zmq::sockopt::curve_serverkey, server_public_z85);
  socket.set(zmq::sockopt::curve_publickey, PublicKeyOf(secret_z85));
  socket.set(zmq::sockopt::curve_secretkey, secret_z85);
}

ZapHandler::ZapHandler(zmq::context_t& context, std::set<std::string> allowed_z85)
    : socket_(context, zmq::socket_type::rep), allowed_(std::move(allowed_z85)) {
  socket_.set(zmq::sockopt::linger, 0);
  socket_.bind("inproc://zeromq.zap.01");
  thread_ = std::thread([this] { Serve(); });
}

ZapHandler::~ZapHandler() {
  stop_ = true;
  thread_.join();
}

void ZapHandler::Serve() {
  while (!stop_.load()) {
    zmq::pollitem_t item{socket_.handle(), 0, ZMQ_POLLIN, 0};
    try {
      zmq::poll(&item, 1, std::chrono::milliseconds(100));
    } catch (const zmq::error_t& e) {
      if (e.num() == ETERM) return;  // the context is going away
      continue;                      // EINTR
    }
    if (!(item.revents & ZMQ_POLLIN)) continue;
    std::vector<zmq::message_t> frames;
    do {
      frames.emplace_back();
      if (!socket_.recv(frames.back(), zmq::recv_flags::dontwait)) break;
    } while (socket_.get(zmq::sockopt::rcvmore));
    // ZAP 1.0 request: version, request id, domain, address, identity, mechanism, credentials.
    const std::string version = frames.size() > 0 ? frames[0].to_string() : "";
    const std::string request_id = frames.size() > 1 ? frames[1].to_string() : "";
    bool ok = false;
    std::string user_id;
    if (frames.size() >= 7 && version == "1.0" && frames[2].to_string() == kZapDomain &&
        frames[5].to_string() == "CURVE" && frames[6].size() == 32) {
      user_id = Z85Of(static_cast<const uint8_t*>(frames[6].data()));
      ok = allowed_.count(user_id) > 0;
    }
    (ok ? admitted_ : refused_).fetch_add(1);
    const std::string status = ok ? "200" : "400";
    const std::string text = ok ? "OK" : "key not on the allow-list";
    socket_.send(zmq::buffer(std::string("1.0")), zmq::send_flags::sndmore);
    socket_.send(zmq::buffer(request_id), zmq::send_flags::sndmore);
    socket_.send(zmq::buffer(status), zmq::send_flags::sndmore);
    socket_.send(zmq::buffer(text), zmq::send_flags::sndmore);
    socket_.send(zmq::buffer(ok ? user_id : std::string()), zmq::send_flags::sndmore);
    socket_.send(zmq::buffer(std::string()), zmq::send_flags::none);
  }
}

bool IsLocalEndpoint(const std::string& endpoint) {
  return endpoint.rfind("tcp://127.", 0) == 0 || endpoint.rfind("tcp://localhost:", 0) == 0 ||
         endpoint.rfind("ipc://", 0) == 0 || endpoint.rfind("inproc://", 0) == 0;
}

}  // namespace marla
