// The ATI Net F/T of rig/netft_force.h. ViSP's headers stay in this file.
#include "rig/netft_force.h"

#include <arpa/inet.h>
#include <dirent.h>
#include <netdb.h>
#include <poll.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <unistd.h>

#include <chrono>
#include <condition_variable>
#include <cstring>
#include <mutex>
#include <set>
#include <stdexcept>
#include <thread>
#include <visp3/core/vpException.h>
#include <visp3/sensor/vpForceTorqueAtiNetFTSensor.h>

namespace softservo::rig {
namespace {

using SteadyClock = std::chrono::steady_clock;

// The process's socket descriptors (to find the one ViSP's client opens).
std::set<int> SocketFds() {
  std::set<int> fds;
  DIR* dir = opendir("/proc/self/fd");
  if (!dir) return fds;
  while (const dirent* e = readdir(dir)) {
    const int fd = std::atoi(e->d_name);
    struct stat st;
    if (e->d_name[0] != '.' && fstat(fd, &st) == 0 && S_ISSOCK(st.st_mode)) fds.insert(fd);
  }
  closedir(dir);
  return fds;
}

sockaddr_in Resolve(const std::string& host, int port) {
  sockaddr_in addr = {};
  addr.sin_family = AF_INET;
  addr.sin_port = htons(static_cast<uint16_t>(port));
  if (inet_pton(AF_INET, host.c_str(), &addr.sin_addr) == 1) return addr;
  addrinfo hints = {}, *found = nullptr;
  hints.ai_family = AF_INET;
  hints.ai_socktype = SOCK_DGRAM;
  if (getaddrinfo(host.c_str(), nullptr, &hints, &found) != 0 || !found)
    throw std::runtime_error("netft: cannot resolve host '" + host + "'");
  addr.sin_addr = reinterpret_cast<const sockaddr_in*>(found->ai_addr)->sin_addr;
  freeaddrinfo(found);
  return addr;
}

// An RDT request: header 0x1234, command, sample count (Net F/T manual, 9.1).
void RdtRequest(uint8_t out[8], uint16_t command, uint32_t samples) {
  const uint16_t header = htons(0x1234), cmd = htons(command);
  const uint32_t n = htonl(samples);
  std::memcpy(out, &header, 2);
  std::memcpy(out + 2, &cmd, 2);
  std::memcpy(out + 4, &n, 4);
}

// One record asked for on a socket of our own, answered within timeout_s.
void Probe(const sockaddr_in& addr, double timeout_s, const std::string& name) {
  const int fd = socket(AF_INET, SOCK_DGRAM, 0);
  if (fd < 0) throw std::runtime_error(name + ": socket: " + std::strerror(errno));
  uint8_t request[8];
  RdtRequest(request, 0x0002, 1);
  sendto(fd, request, sizeof request, 0, reinterpret_cast<const sockaddr*>(&addr), sizeof addr);
  pollfd p = {fd, POLLIN, 0};
  const int ready = poll(&p, 1, static_cast<int>(1e3 * timeout_s));
  uint8_t record[36];
  const ssize_t got = ready > 0 ? recv(fd, record, sizeof record, 0) : -1;
  close(fd);
  if (got != static_cast<ssize_t>(sizeof record))
    throw std::runtime_error(name + ": no RDT record within " + std::to_string(timeout_s) +
                             " s (is the sensor on, and its address right?)");
}

// Wakes a reader blocked in ViSP's receive on `fd`: a record with an error status sent to
// that socket's own port (ViSP throws on it).
void Wake(int fd) {
  sockaddr_in local = {};
  socklen_t len = sizeof local;
  if (getsockname(fd, reinterpret_cast<sockaddr*>(&local), &len) != 0 || local.sin_port == 0) return;
  local.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  uint8_t record[36] = {};
  const uint32_t status = htonl(0xFFFFFFFFu);
  std::memcpy(record + 8, &status, 4);
  const int out = socket(AF_INET, SOCK_DGRAM, 0);
  if (out < 0) return;
  sendto(out, record, sizeof record, 0, reinterpret_cast<const sockaddr*>(&local), sizeof local);
  close(out);
}

}  // namespace

struct NetFtForce::Reader {
  std::mutex mutex;
  std::condition_variable changed;
  ForceReading latest;
  SteadyClock::time_point stamp;
  std::string error;
  bool quit = false, finished = false, bias_requested = false;
  int bias_generation = 0;
  std::unique_ptr<vpForceTorqueAtiNetFTSensor> sensor;
  int visp_fd = -1;

  void Run(unsigned bias_samples);
  void Publish(const vpColVector& ft);
};

void NetFtForce::Reader::Publish(const vpColVector& ft) {
  std::lock_guard<std::mutex> lock(mutex);
  latest.force_n = {ft[0], ft[1], ft[2]};
  latest.torque_nm = {ft[3], ft[4], ft[5]};
  ++latest.count;
  stamp = SteadyClock::now();
}

void NetFtForce::Reader::Run(unsigned bias_samples) {
  try {
    if (!sensor->startStreaming()) throw std::runtime_error("streaming did not start");
    Publish(sensor->getForceTorque());
    for (;;) {
      bool bias = false;
      {
        std::lock_guard<std::mutex> lock(mutex);
        if (quit) break;
        std::swap(bias, bias_requested);
      }
      if (!sensor->waitForNewData(50)) continue;
      if (bias) {
        sensor->bias(bias_samples);
        std::lock_guard<std::mutex> lock(mutex);
        ++bias_generation;
        changed.notify_all();
        continue;
      }
      Publish(sensor->getForceTorque());
    }
  } catch (const std::exception& e) {
    std::lock_guard<std::mutex> lock(mutex);
    if (!quit) error = e.what();
  }
  std::lock_guard<std::mutex> lock(mutex);
  finished = true;
  changed.notify_all();
}

std::optional<NetFtOptions> ParseNetFtSpec(const std::string& spec) {
  const std::string prefix = "netft:";
  if (spec.rfind(prefix, 0) != 0 || spec.size() == prefix.size()) return std::nullopt;
  NetFtOptions o;
  o.host = spec.substr(prefix.size());
  if (const size_t colon = o.host.rfind(':'); colon != std::string::npos) {
    try {
      size_t used = 0;
      o.port = std::stoi(o.host.substr(colon + 1), &used);
      if (used != o.host.size() - colon - 1 || o.port <= 0 || o.port > 65535) return std::nullopt;
    } catch (const std::exception&) {
      return std::nullopt;
    }
    o.host.resize(colon);
  }
  if (o.host.empty()) return std::nullopt;
  return o;
}

NetFtForce::NetFtForce(NetFtOptions options) : options_(std::move(options)), reader_(std::make_shared<Reader>()) {
  Probe(Resolve(options_.host, options_.port), options_.timeout_s, Name());
  const std::set<int> before = SocketFds();
  try {
    reader_->sensor = std::make_unique<vpForceTorqueAtiNetFTSensor>(options_.host, options_.port);
  } catch (const vpException& e) {
    throw std::runtime_error(Name() + ": " + e.what());
  }
  reader_->sensor->setCountsPerForce(options_.counts_per_force);
  reader_->sensor->setCountsPerTorque(options_.counts_per_torque);
  std::set<int> opened;
  for (int fd : SocketFds())
    if (!before.count(fd)) opened.insert(fd);
  if (opened.size() == 1) reader_->visp_fd = *opened.begin();
  std::thread([reader = reader_, n = options_.bias_samples] { reader->Run(n); }).detach();
}

NetFtForce::~NetFtForce() {
  std::unique_lock<std::mutex> lock(reader_->mutex);
  reader_->quit = true;
  if (reader_->visp_fd >= 0 && !reader_->finished) Wake(reader_->visp_fd);
  // a reader that cannot be woken keeps its state (shared) until the process ends
  reader_->changed.wait_for(lock, std::chrono::seconds(1), [this] { return reader_->finished; });
}

std::string NetFtForce::Name() const { return "netft:" + options_.host + ":" + std::to_string(options_.port); }

ForceReading NetFtForce::Latest() {
  std::lock_guard<std::mutex> lock(reader_->mutex);
  ForceReading r = reader_->latest;
  if (!reader_->error.empty()) {
    r.valid = false;
    r.error = reader_->error;
  } else if (r.count == 0) {
    r.valid = false;
    r.error = "no reading yet";
  } else {
    r.valid = true;
    r.age_s = std::chrono::duration<double>(SteadyClock::now() - reader_->stamp).count();
  }
  return r;
}

bool NetFtForce::Bias(std::string* why) {
  std::unique_lock<std::mutex> lock(reader_->mutex);
  const int generation = reader_->bias_generation;
  reader_->bias_requested = true;
  // ViSP's bias(n) waits ~5 ms between its n samples
  const double limit_s = options_.timeout_s + 0.01 * options_.bias_samples;
  const bool done = reader_->changed.wait_for(lock, std::chrono::duration<double>(limit_s), [&] {
    return reader_->bias_generation != generation || reader_->finished;
  });
  if (done && reader_->bias_generation != generation) return true;
  if (why)
    *why = Name() + ": bias not done within " + std::to_string(limit_s) + " s" +
           (reader_->error.empty() ? "" : " (" + reader_->error + ")");
  return false;
}

}  // namespace softservo::rig
