// CURVE authentication and encryption for the runtime's sockets (ZeroMQ CurveZMQ + ZAP).
//
// Key files hold one Z85 key (40 characters) and a newline: `marla keygen PATH` writes
// PATH.public and PATH.secret (mode 0600). A secret key file that others can read (or the
// group write) is refused.
//
// The learner is the CURVE server. Its ZapHandler (one thread, bound in the socket's own
// context) admits only the public keys of an allow-list; ZAP domain enforcement is switched on,
// so without a running handler every client is refused (libzmq 4.3 otherwise fails open: a
// CURVE server with no ZAP handler admits every key). CURVE options are set before bind/connect
// (after, they would not apply).
#ifndef MARLA_WIRE_CURVE_H_
#define MARLA_WIRE_CURVE_H_

#include <atomic>
#include <cstdint>
#include <set>
#include <stdexcept>
#include <string>
#include <thread>
#include <zmq.hpp>

namespace marla {

class KeyError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// Writes PATH.public and PATH.secret (0600); refuses to overwrite either. Throws KeyError.
void WriteKeyPair(const std::string& path);
// Read and check one key file (Z85, 40 characters). ReadSecretKey also refuses a file whose
// mode lets others read or write it, or the group write it. Throw KeyError naming the file and the problem.
std::string ReadPublicKey(const std::string& path);
std::string ReadSecretKey(const std::string& path);
std::string PublicKeyOf(const std::string& secret_z85);
// The public keys of every *.public file in `dir`. Throws KeyError when there is none.
std::set<std::string> ReadAllowList(const std::string& dir);

inline constexpr char kZapDomain[] = "marla";

// Loopback, ipc:// or inproc://: an endpoint only this host can reach. Servers without CURVE
// keys refuse any other unless told otherwise (--insecure-bind-all).
bool IsLocalEndpoint(const std::string& endpoint);

// Socket settings; call before bind / connect.
void MakeCurveServer(zmq::socket_t& socket, const std::string& secret_z85);
void MakeCurveClient(zmq::socket_t& socket, const std::string& secret_z85, const std::string& server_public_z85);

// Answers ZAP requests on inproc://zeromq.zap.01 of `context` until destroyed.
class ZapHandler {
 public:
  ZapHandler(zmq::context_t& context, std::set<std::string> allowed_z85);
  ~ZapHandler();
  ZapHandler(const ZapHandler&) = delete;
  ZapHandler& operator=(const ZapHandler&) = delete;

  uint64_t admitted() const { return admitted_.load(); }
  uint64_t refused() const { return refused_.load(); }

 private:
  void Serve();

  zmq::socket_t socket_;
  std::set<std::string> allowed_;
  std::atomic<bool> stop_{false};
  std::atomic<uint64_t> admitted_{0}, refused_{0};
  std::thread thread_;
};

}  // namespace marla

#endif  // MARLA_WIRE_CURVE_H_
