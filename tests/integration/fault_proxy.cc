#include "tests/integration/fault_proxy.h"

#include <arpa/inet.h>
#include <fcntl.h>
#include <netinet/in.h>
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <chrono>
#include <deque>
#include <memory>
#include <random>
#include <stdexcept>
#include <vector>

namespace marla {
namespace {

using Clock = std::chrono::steady_clock;

sockaddr_in Loopback(int port) {
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_port = htons(static_cast<uint16_t>(port));
  addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  return addr;
}

void SetNonBlocking(int fd) { fcntl(fd, F_SETFL, fcntl(fd, F_GETFL) | O_NONBLOCK); }

// Closes with RST instead of FIN.
void Reset(int fd) {
  linger l{1, 0};
  setsockopt(fd, SOL_SOCKET, SO_LINGER, &l, sizeof l);
  close(fd);
}

// One direction of a connection: bytes read from `from`, waiting (until `due`) to go to `to`.
struct Chunk {
  Clock::time_point due;
  std::string bytes;
};
struct Pipe {
  int from, to;
  std::deque<Chunk> queue;
};
struct Connection {
  int client, upstream;
  Pipe up, down;  // client -> upstream, upstream -> client
  bool dead = false;
};

}  // namespace

FaultProxy::FaultProxy(int upstream_port, uint64_t seed) : upstream_port_(upstream_port), seed_(seed) {
  listen_fd_ = socket(AF_INET, SOCK_STREAM, 0);
  const int one = 1;
  setsockopt(listen_fd_, SOL_SOCKET, SO_REUSEADDR, &one, sizeof one);
  sockaddr_in addr = Loopback(0);
  if (bind(listen_fd_, reinterpret_cast<sockaddr*>(&addr), sizeof addr) != 0 || listen(listen_fd_, 64) != 0) {
    throw std::runtime_error("fault proxy: cannot listen on 127.0.0.1");
  }
  socklen_t len = sizeof addr;
  getsockname(listen_fd_, reinterpret_cast<sockaddr*>(&addr), &len);
  port_ = ntohs(addr.sin_port);
  SetNonBlocking(listen_fd_);
  thread_ = std::thread([this] { Loop(); });
}

FaultProxy::~FaultProxy() {
  stop_ = true;
  thread_.join();
  close(listen_fd_);
}

void FaultProxy::SetMode(Mode mode, int delay_ms, double corrupt_probability) {
  std::lock_guard<std::mutex> lock(mutex_);
  mode_ = mode;
  delay_ms_ = delay_ms;
  corrupt_probability_ = corrupt_probability;
}

void FaultProxy::Loop() {
  std::mt19937_64 rng(seed_);
  std::vector<std::unique_ptr<Connection>> connections;
  std::vector<char> buffer(64 * 1024);
  while (!stop_) {
    Mode mode;
    int delay_ms;
    double corrupt_probability;
    {
      std::lock_guard<std::mutex> lock(mutex_);
      mode = mode_;
      delay_ms = delay_ms_;
      corrupt_probability = corrupt_probability_;
    }
    if (reset_requested_.exchange(false)) {
      for (auto& c : connections) {
        Reset(c->client);
        Reset(c->upstream);
      }
      connections.clear();
    }
    const bool hold = mode == Mode::kBlackhole;
    // Poll: the listener and every socket for reading (unless held), for writing when a chunk is due.
    std::vector<pollfd> fds;
    fds.push_back({listen_fd_, static_cast<short>(hold ? 0 : POLLIN), 0});
    const auto now = Clock::now();
    for (auto& c : connections) {
      for (Pipe* p : {&c->up, &c->down}) {
        const bool due = !hold && !p->queue.empty() && p->queue.front().due <= now;
        fds.push_back({p->from, static_cast<short>(hold || p->queue.size() > 256 ? 0 : POLLIN), 0});
        fds.push_back({p->to, static_cast<short>(due ? POLLOUT : 0), 0});
      }
    }
    poll(fds.data(), fds.size(), 5);
    // Only the connections that were polled have entries in fds; ones accepted below wait for
    // the next round (reading past fds was a heap overflow ThreadSanitizer found).
    const size_t polled = connections.size();
    if (fds[0].revents & POLLIN) {
      for (int fd; (fd = accept(listen_fd_, nullptr, nullptr)) >= 0;) {
        const int upstream = socket(AF_INET, SOCK_STREAM, 0);
        sockaddr_in addr = Loopback(upstream_port_);
        if (connect(upstream, reinterpret_cast<sockaddr*>(&addr), sizeof addr) != 0) {
          close(upstream);
          Reset(fd);
          continue;
        }
        SetNonBlocking(fd);
        SetNonBlocking(upstream);
        auto c = std::make_unique<Connection>();
        c->client = fd;
        c->upstream = upstream;
        c->up = {fd, upstream, {}};
        c->down = {upstream, fd, {}};
        connections.push_back(std::move(c));
        ++connections_;
      }
    }
    size_t i = 1;
    for (size_t index = 0; index < polled; ++index) {
      Connection* c = connections[index].get();
      for (Pipe* p : {&c->up, &c->down}) {
        const pollfd& in = fds[i++];
        const pollfd& out = fds[i++];
        if (!hold && (in.revents & (POLLIN | POLLHUP | POLLERR))) {
          const ssize_t n = read(p->from, buffer.data(), buffer.size());
          if (n <= 0) {
            c->dead = true;
          } else {
            std::string bytes(buffer.data(), static_cast<size_t>(n));
            if (mode == Mode::kCorrupt && std::uniform_real_distribution<double>(0, 1)(rng) < corrupt_probability) {
              bytes[rng() % bytes.size()] ^= static_cast<char>(1 + rng() % 255);
              ++bytes_corrupted_;
            }
            const auto due = Clock::now() + std::chrono::milliseconds(mode == Mode::kDelay ? delay_ms : 0);
            p->queue.push_back({due, std::move(bytes)});
          }
        }
        if (out.revents & POLLOUT) {
          while (!p->queue.empty() && p->queue.front().due <= Clock::now()) {
            std::string& bytes = p->queue.front().bytes;
            const ssize_t n = send(p->to, bytes.data(), bytes.size(), MSG_NOSIGNAL);
            if (n < 0) {
              if (errno != EAGAIN && errno != EWOULDBLOCK) c->dead = true;
              break;
            }
            bytes_forwarded_ += static_cast<uint64_t>(n);
            bytes.erase(0, static_cast<size_t>(n));
            if (!bytes.empty()) break;
            p->queue.pop_front();
          }
        }
        if (!hold && (out.revents & (POLLHUP | POLLERR))) c->dead = true;
      }
    }
    // A side that closed: close the other too (what was queued for it is lost, as on a real link).
    for (auto it = connections.begin(); it != connections.end();) {
      if ((*it)->dead) {
        close((*it)->client);
        close((*it)->upstream);
        it = connections.erase(it);
      } else {
        ++it;
      }
    }
  }
  for (auto& c : connections) {
    close(c->client);
    close(c->upstream);
  }
}

}  // namespace marla
