#include "learner/data_parallel.h"

#include <torch/torch.h>

#include <cstring>
#include <torch/csrc/distributed/c10d/FileStore.hpp>
#include <torch/csrc/distributed/c10d/ProcessGroupGloo.hpp>
#include <torch/csrc/distributed/c10d/TCPStore.hpp>

namespace marla {

struct DataParallelGroup::Impl {
  c10::intrusive_ptr<c10d::Store> store;
  c10::intrusive_ptr<c10d::ProcessGroupGloo> group;

  // Waits for one collective; a peer that died or hangs surfaces here.
  static void Wait(const c10::intrusive_ptr<c10d::Work>& work, const char* op, const char* what) {
    try {
      work->wait();
    } catch (const std::exception& e) {
      throw DataParallelError(std::string("learner ranks: ") + op + " of " + what + " failed: " + e.what());
    }
  }
};

DataParallelGroup::DataParallelGroup(std::unique_ptr<Impl> impl, int rank, int ranks)
    : impl_(std::move(impl)), rank_(rank), ranks_(ranks) {}

DataParallelGroup::~DataParallelGroup() = default;

std::unique_ptr<DataParallelGroup> DataParallelGroup::Join(const std::string& rendezvous, int rank, int ranks,
                                                           std::chrono::milliseconds timeout,
                                                           const std::string& interface) {
  if (ranks < 1 || rank < 0 || rank >= ranks) {
    throw std::invalid_argument("learner ranks: rank " + std::to_string(rank) + " of " + std::to_string(ranks));
  }
  auto impl = std::make_unique<Impl>();
  try {
    // The device first: a wrong interface is named at once, not after the store's timeout.
    auto gloo_options = c10d::ProcessGroupGloo::Options::create(timeout);
    if (interface.empty()) {
      gloo_options->devices.push_back(c10d::ProcessGroupGloo::createDefaultDevice());
    } else {
      try {
        gloo_options->devices.push_back(c10d::ProcessGroupGloo::createDeviceForInterface(interface));
      } catch (const std::exception& e) {
        throw std::runtime_error("network interface '" + interface + "' is not usable here: " + e.what());
      }
    }
    if (rendezvous.rfind("file:", 0) == 0 && rendezvous.size() > 5) {
      impl->store = c10::make_intrusive<c10d::FileStore>(rendezvous.substr(5), ranks);
    } else if (rendezvous.rfind("tcp:", 0) == 0) {
      const std::string address = rendezvous.substr(4);
      const size_t colon = address.rfind(':');
      if (colon == std::string::npos || colon == 0) {
        throw std::invalid_argument("learner ranks: rendezvous " + rendezvous + " is not tcp:HOST:PORT");
      }
      const std::string port_text = address.substr(colon + 1);
      const bool digits =
          !port_text.empty() && port_text.size() <= 5 && port_text.find_first_not_of("0123456789") == std::string::npos;
      const int port = digits ? std::stoi(port_text) : 0;
      if (port < 1 || port > 65535) {
        throw std::invalid_argument("learner ranks: rendezvous " + rendezvous + ": port '" + port_text +
                                    "' is not in 1..65535");
      }
      c10d::TCPStoreOptions options;
      options.port = static_cast<uint16_t>(port);
      options.isServer = rank == 0;
      options.numWorkers = ranks;
      options.timeout = timeout;
      impl->store = c10::make_intrusive<c10d::TCPStore>(address.substr(0, colon), options);
    } else {
      throw std::invalid_argument("learner ranks: rendezvous '" + rendezvous +
                                  "' is neither file:PATH nor tcp:HOST:PORT");
    }
    impl->store->setTimeout(timeout);
    impl->group = c10::make_intrusive<c10d::ProcessGroupGloo>(impl->store, rank, ranks, gloo_options);
  } catch (const std::invalid_argument&) {
    throw;
  } catch (const std::exception& e) {
    throw DataParallelError("learner ranks: rank " + std::to_string(rank) + " of " + std::to_string(ranks) +
                            " could not join at " + rendezvous + ": " + e.what());
  }
  return std::unique_ptr<DataParallelGroup>(new DataParallelGroup(std::move(impl), rank, ranks));
}

void DataParallelGroup::AllReduceSum(float* values, int64_t count, const char* what) {
  std::vector<at::Tensor> tensors{torch::from_blob(values, {count}, torch::kFloat32)};
  Impl::Wait(impl_->group->allreduce(tensors), "all-reduce", what);
}

void DataParallelGroup::Broadcast(std::string& bytes, const char* what) {
  auto size = torch::tensor({static_cast<int64_t>(bytes.size())}, torch::kInt64);
  std::vector<at::Tensor> sizes{size};
  Impl::Wait(impl_->group->broadcast(sizes), "broadcast", what);
  const int64_t n = size.item<int64_t>();
  if (n < 0) throw DataParallelError(std::string("learner ranks: broadcast of ") + what + ": negative size");
  auto data = torch::empty({std::max<int64_t>(n, 1)}, torch::kUInt8);
  if (rank_ == 0 && n > 0) std::memcpy(data.data_ptr<uint8_t>(), bytes.data(), static_cast<size_t>(n));
  std::vector<at::Tensor> payload{data};
  Impl::Wait(impl_->group->broadcast(payload), "broadcast", what);
  if (rank_ != 0) bytes.assign(reinterpret_cast<const char*>(data.data_ptr<uint8_t>()), static_cast<size_t>(n));
}

std::vector<uint64_t> DataParallelGroup::AllGather(uint64_t value, const char* what) {
  int64_t as_signed;
  std::memcpy(&as_signed, &value, sizeof value);
  std::vector<at::Tensor> input{torch::tensor({as_signed}, torch::kInt64)};
  std::vector<std::vector<at::Tensor>> output(1);
  for (int r = 0; r < ranks_; ++r) output[0].push_back(torch::empty({1}, torch::kInt64));
  Impl::Wait(impl_->group->allgather(output, input), "all-gather", what);
  std::vector<uint64_t> values;
  for (const auto& t : output[0]) {
    const int64_t v = t.item<int64_t>();
    uint64_t u;
    std::memcpy(&u, &v, sizeof u);
    values.push_back(u);
  }
  return values;
}

Shard ShardOf(int64_t rows, int rank, int ranks) {
  const int64_t base = rows / ranks, extra = rows % ranks;
  const int64_t begin = rank * base + std::min<int64_t>(rank, extra);
  return {begin, begin + base + (rank < extra ? 1 : 0)};
}

}  // namespace marla
