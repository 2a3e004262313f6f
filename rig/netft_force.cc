#include "rig/netft_force.h"

#include <arpa/inet.h>
#include <netdb.h>
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <cctype>
#include <cerrno>
#include <chrono>
#include <cmath>
#include <condition_variable>
#include <cstring>
#include <limits>
#include <mutex>
#include <stdexcept>
#include <thread>

namespace softservo::rig {
namespace {

using SteadyClock = std::chrono::steady_clock;

constexpr uint16_t kCommandStop = 0x0000, kCommandRealtime = 0x0002;
constexpr size_t kRecordBytes = 36;
constexpr int kPollMs = 10;

sockaddr_in Resolve(const std::string& host, int port, const std::string& name) {
  sockaddr_in addr = {};
  addr.sin_family = AF_INET;
  addr.sin_port = htons(static_cast<uint16_t>(port));
  if (inet_pton(AF_INET, host.c_str(), &addr.sin_addr) == 1) return addr;
  addrinfo hints = {}, *found = nullptr;
  hints.ai_family = AF_INET;
  if (getaddrinfo(host.c_str(), nullptr, &hints, &found) != 0 || !found)
    throw std::runtime_error(name + ": cannot resolve host '" + host + "'");
  addr.sin_addr = reinterpret_cast<const sockaddr_in*>(found->ai_addr)->sin_addr;
  freeaddrinfo(found);
  return addr;
}

double Remaining(SteadyClock::time_point deadline) {
  return std::chrono::duration<double>(deadline - SteadyClock::now()).count();
}

// Waits for fd to be ready for `events` until the deadline: false on timeout.
bool WaitFor(int fd, short events, SteadyClock::time_point deadline) {
  for (;;) {
    const double left = Remaining(deadline);
    if (left <= 0) return false;
    pollfd p = {fd, events, 0};
    const int r = poll(&p, 1, std::max(1, static_cast<int>(std::ceil(1e3 * left))));
    if (r > 0) return true;
    if (r < 0 && errno != EINTR) return false;
  }
}

// GET /netftapi2.xml from host:port, within timeout_s; the body, or throws.
std::string HttpGet(const sockaddr_in& addr, const std::string& host, const std::string& path, double timeout_s,
                    const std::string& url) {
  const auto deadline = SteadyClock::now() + std::chrono::duration_cast<SteadyClock::duration>(
                                                 std::chrono::duration<double>(timeout_s));
  const int fd = socket(AF_INET, SOCK_STREAM | SOCK_NONBLOCK | SOCK_CLOEXEC, 0);
  if (fd < 0) throw std::runtime_error(url + ": socket: " + std::strerror(errno));
  auto fail = [&](const std::string& what) {
    close(fd);
    throw std::runtime_error(url + ": " + what);
  };
  if (connect(fd, reinterpret_cast<const sockaddr*>(&addr), sizeof addr) != 0 && errno != EINPROGRESS)
    fail(std::string("connect: ") + std::strerror(errno));
  if (!WaitFor(fd, POLLOUT, deadline)) fail("no connection within " + std::to_string(timeout_s) + " s");
  int err = 0;
  socklen_t len = sizeof err;
  getsockopt(fd, SOL_SOCKET, SO_ERROR, &err, &len);
  if (err != 0) fail(std::string("connect: ") + std::strerror(err));
  const std::string request = "GET " + path + " HTTP/1.0\r\nHost: " + host + "\r\nConnection: close\r\n\r\n";
  if (send(fd, request.data(), request.size(), MSG_NOSIGNAL) != static_cast<ssize_t>(request.size()))
    fail(std::string("send: ") + std::strerror(errno));
  std::string response;
  for (;;) {
    if (!WaitFor(fd, POLLIN, deadline)) fail("no complete answer within " + std::to_string(timeout_s) + " s");
    char buf[4096];
    const ssize_t n = recv(fd, buf, sizeof buf, 0);
    if (n == 0) break;
    if (n < 0) {
      if (errno == EINTR || errno == EAGAIN) continue;
      fail(std::string("recv: ") + std::strerror(errno));
    }
    response.append(buf, static_cast<size_t>(n));
  }
  close(fd);
  const size_t line_end = response.find("\r\n");
  const std::string status = response.substr(0, line_end);
  if (status.find(" 200") == std::string::npos) throw std::runtime_error(url + ": answered '" + status + "'");
  const size_t body = response.find("\r\n\r\n");
  return body == std::string::npos ? "" : response.substr(body + 4);
}

// The text inside <tag>...</tag> without surrounding white space, or nullopt (also for
// an empty element).
std::optional<std::string> XmlText(const std::string& xml, const std::string& tag) {
  const std::string open = "<" + tag + ">";
  const size_t at = xml.find(open);
  if (at == std::string::npos) return std::nullopt;
  const size_t from = at + open.size(), to = xml.find("</" + tag + ">", from);
  if (to == std::string::npos) return std::nullopt;
  const std::string text = xml.substr(from, to - from);
  const size_t first = text.find_first_not_of(" \t\r\n");
  if (first == std::string::npos) return std::nullopt;
  return text.substr(first, text.find_last_not_of(" \t\r\n") + 1 - first);
}

// The number inside <tag>...</tag>, or NaN.
double XmlNumber(const std::string& xml, const std::string& tag) {
  const std::optional<std::string> found = XmlText(xml, tag);
  if (!found) return std::nan("");
  try {
    size_t used = 0;
    const std::string& text = *found;
    const double v = std::stod(text, &used);
    return used == text.size() ? v : std::nan("");
  } catch (const std::exception&) {
    return std::nan("");
  }
}

// A unit's name reduced for comparison: lower case, letters and digits only.
std::string UnitKey(const std::string& name) {
  std::string key;
  for (const char c : name)
    if (std::isalnum(static_cast<unsigned char>(c))) key += static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return key;
}

// Whether `text` names `unit`: its name, or its name without the "f" of lbf / kgf / gf
// ("lbf-in", "lb-in", "LBF IN" and "lbfin" are one unit).
bool NamesUnit(const std::string& text, const NetFtUnit& unit) {
  std::string plain = unit.name;
  for (const char* with_f : {"lbf", "kgf", "gf"}) {
    const size_t at = plain.find(with_f);
    if (at != std::string::npos) plain.erase(at + std::strlen(with_f) - 1, 1);
  }
  const std::string key = UnitKey(text);
  return key == UnitKey(unit.name) || key == UnitKey(plain);
}

// The unit of one quantity from its code tag and its name tag (either may be absent, not
// both; they must agree); false with the reason.
template <size_t N>
bool XmlUnit(const std::string& xml, const NetFtUnit (&table)[N], const char* code_tag, const char* name_tag,
             const char* quantity, NetFtUnit* unit, std::string* why) {
  std::string choices;
  for (const NetFtUnit& u : table) choices += (choices.empty() ? "" : ", ") + std::to_string(u.code) + " " + u.name;
  const std::optional<std::string> code_text = XmlText(xml, code_tag), name_text = XmlText(xml, name_tag);
  const NetFtUnit* by_code = nullptr;
  const NetFtUnit* by_name = nullptr;
  if (code_text) {
    const double code = XmlNumber(xml, code_tag);
    for (const NetFtUnit& u : table)
      if (code == u.code) by_code = &u;
    if (!by_code) {
      *why = std::string("<") + code_tag + "> (" + quantity + " unit): expected a code of " + choices + ", got '" +
             *code_text + "'";
      return false;
    }
  }
  if (name_text) {
    for (const NetFtUnit& u : table)
      if (NamesUnit(*name_text, u)) by_name = &u;
    if (!by_name) {
      *why = std::string("<") + name_tag + "> (" + quantity + " unit): expected one of " + choices + ", got '" +
             *name_text + "'";
      return false;
    }
  }
  if (!by_code && !by_name) {
    *why = std::string("no <") + code_tag + "> or <" + name_tag + "> (the " + quantity +
           " unit the counts are per): cannot tell the counts' unit";
    return false;
  }
  if (by_code && by_name && by_code != by_name) {
    *why = std::string("<") + code_tag + "> " + *code_text + " (" + by_code->name + ") and <" + name_tag + "> '" +
           *name_text + "' disagree on the " + quantity + " unit";
    return false;
  }
  *unit = by_code ? *by_code : *by_name;
  return true;
}

}  // namespace

void NetFtRequest(uint8_t out[8], uint16_t command, uint32_t samples) {
  const uint16_t header = htons(0x1234), cmd = htons(command);
  const uint32_t n = htonl(samples);
  std::memcpy(out, &header, 2);
  std::memcpy(out + 2, &cmd, 2);
  std::memcpy(out + 4, &n, 4);
}

bool ParseNetFtXml(const std::string& xml, NetFtXmlCalibration* out, std::string* why) {
  NetFtXmlCalibration c;
  c.sensor_counts_per_force = XmlNumber(xml, "cfgcpf");
  c.sensor_counts_per_torque = XmlNumber(xml, "cfgcpt");
  std::string problem;
  if (!(c.sensor_counts_per_force > 0)) problem = "no positive <cfgcpf> (counts per force)";
  else if (!(c.sensor_counts_per_torque > 0)) problem = "no positive <cfgcpt> (counts per torque)";
  else if (XmlUnit(xml, kNetFtForceUnits, "cfgfu", "scfgfu", "force", &c.force_unit, &problem) &&
           XmlUnit(xml, kNetFtTorqueUnits, "cfgtu", "scfgtu", "torque", &c.torque_unit, &problem)) {
    // counts per unit -> counts per N (a unit is `si` N)
    c.counts_per_force = c.sensor_counts_per_force / c.force_unit.si;
    c.counts_per_torque = c.sensor_counts_per_torque / c.torque_unit.si;
    *out = c;
    return true;
  }
  if (why) *why = problem;
  return false;
}

std::optional<NetFtOptions> ParseNetFtSpec(const std::string& spec, std::string* why) {
  auto bad = [&](const std::string& what) -> std::optional<NetFtOptions> {
    if (why) *why = "expected netft:HOST[:PORT] (PORT 1-65535), got '" + spec + "': " + what;
    return std::nullopt;
  };
  const std::string prefix = "netft:";
  if (spec.rfind(prefix, 0) != 0) return bad("no netft: prefix");
  NetFtOptions o;
  o.host = spec.substr(prefix.size());
  if (const size_t colon = o.host.rfind(':'); colon != std::string::npos) {
    const std::string port = o.host.substr(colon + 1);
    if (port.empty() || port.find_first_not_of("0123456789") != std::string::npos || port.size() > 5)
      return bad("the port is not a number");
    o.port = std::stoi(port);
    if (o.port < 1 || o.port > 65535) return bad("the port is out of range");
    o.host.resize(colon);
  }
  if (o.host.empty()) return bad("no host");
  if (o.host.find_first_of(" /:@") != std::string::npos) return bad("the host is not an address or a name");
  return o;
}

bool ParseNetFtCounts(const std::string& spec, NetFtOptions& options, std::string* why) {
  const size_t colon = spec.find(':');
  try {
    size_t a = 0, b = 0;
    const std::string f = spec.substr(0, colon), t = colon == std::string::npos ? "" : spec.substr(colon + 1);
    const double cpf = std::stod(f, &a), cpt = std::stod(t, &b);
    if (a == f.size() && b == t.size() && cpf > 0 && cpt > 0 && std::isfinite(cpf) && std::isfinite(cpt)) {
      options.counts_per_force = cpf;
      options.counts_per_torque = cpt;
      return true;
    }
  } catch (const std::exception&) {
  }
  if (why) *why = "--force-counts: expected CPF:CPT (counts per N and per N m, both > 0), got '" + spec + "'";
  return false;
}

struct NetFtForce::Reader {
  int fd = -1;
  double cpf = 1, cpt = 1;
  std::mutex mutex;  // everything below
  std::condition_variable changed;
  ForceReading latest;          // biased
  SteadyClock::time_point stamp;
  std::string error;
  bool quit = false, finished = false;
  bool have_sequence = false;
  uint32_t last_sequence = 0;
  using Vector6d = Eigen::Matrix<double, 6, 1>;
  Vector6d bias = Vector6d::Zero(), bias_sum = Vector6d::Zero();
  Vector6d last_tare = Vector6d::Zero();  // the last tare measured, applied or refused
  unsigned bias_wanted = 0, bias_have = 0;
  double max_preload_n = std::numeric_limits<double>::infinity();
  bool tare_refused = false;  // the last tare's |F| was above max_preload_n (not applied)
  uint32_t first_status = 0;  // the status word of the first record with a fault
  int bias_generation = 0;
  std::mutex monitor_mutex;  // held while the monitor runs
  Monitor monitor;
  double max_check_gap_s = 0;  // (mutex) NetFtForce::max_check_gap_s
  SteadyClock::time_point last_check = SteadyClock::now();  // (mutex) the reader's last check

  ForceReading Snapshot() {  // (mutex held)
    ForceReading r = latest;
    if (!error.empty()) {
      r.valid = false;
      r.error = error;
    } else if (r.count == 0) {
      r.valid = false;
      r.error = "no reading yet";
    } else {
      r.valid = true;
      r.age_s = std::chrono::duration<double>(SteadyClock::now() - stamp).count();
    }
    return r;
  }
  void Record(const uint8_t* rec);
  void Run();
};

void NetFtForce::Reader::Record(const uint8_t* rec) {
  uint32_t word[3];
  int32_t counts[6];
  std::memcpy(word, rec, 12);
  std::memcpy(counts, rec + 12, 24);
  const uint32_t sequence = ntohl(word[0]), status = ntohl(word[2]);
  Eigen::Matrix<double, 6, 1> ft;
  for (int i = 0; i < 6; ++i)
    ft[i] = static_cast<int32_t>(ntohl(static_cast<uint32_t>(counts[i]))) / (i < 3 ? cpf : cpt);
  std::lock_guard<std::mutex> lock(mutex);
  if (have_sequence && sequence != last_sequence + 1) {
    const uint32_t gap = sequence - last_sequence - 1;  // (modulo 2^32; a record from the past is no gap)
    if (gap < (1u << 31)) latest.lost += gap;
  }
  if (!have_sequence || sequence - last_sequence < (1u << 31)) last_sequence = sequence;
  have_sequence = true;
  if (status != 0 && first_status == 0) {  // (the first fault is kept: the reading stays invalid)
    first_status = status;
    char s[128];
    std::snprintf(s, sizeof s, "the sensor reports status 0x%08x in record %u (a fault: its web page tells which)",
                  status, sequence);
    error = s;
  }
  if (bias_have < bias_wanted) {
    bias_sum += ft;
    if (++bias_have == bias_wanted) {
      last_tare = bias_sum / bias_wanted;
      tare_refused = !(last_tare.head<3>().norm() <= max_preload_n);
      if (!tare_refused) bias = last_tare;
      bias_wanted = 0;
      ++bias_generation;
      changed.notify_all();
    }
  }
  const Eigen::Matrix<double, 6, 1> b = ft - bias;
  latest.force_n = b.head<3>();
  latest.torque_nm = b.tail<3>();
  ++latest.count;
  stamp = SteadyClock::now();
}

void NetFtForce::Reader::Run() {
  {
    std::lock_guard<std::mutex> lock(mutex);
    last_check = SteadyClock::now();
  }
  for (;;) {
    {
      std::lock_guard<std::mutex> lock(mutex);
      if (quit) break;
    }
    pollfd p = {fd, POLLIN, 0};
    const int ready = poll(&p, 1, kPollMs);
    if (ready > 0) {
      uint8_t rec[64];
      const ssize_t got = recv(fd, rec, sizeof rec, 0);
      if (got == static_cast<ssize_t>(kRecordBytes)) {
        Record(rec);
      } else if (got < 0 && errno != EINTR && errno != EAGAIN) {
        std::lock_guard<std::mutex> lock(mutex);
        if (error.empty()) error = std::string("receive: ") + std::strerror(errno);
      }
    }
    ForceReading r;
    {
      std::lock_guard<std::mutex> lock(mutex);
      r = Snapshot();
      const SteadyClock::time_point now = SteadyClock::now();
      max_check_gap_s = std::max(max_check_gap_s, std::chrono::duration<double>(now - last_check).count());
      last_check = now;
    }
    std::lock_guard<std::mutex> lock(monitor_mutex);
    if (monitor) monitor(r);
  }
  std::lock_guard<std::mutex> lock(mutex);
  finished = true;
  changed.notify_all();
}

NetFtForce::NetFtForce(NetFtOptions options) : options_(std::move(options)), reader_(std::make_shared<Reader>()) {
  const std::string name = Name();
  if (!(options_.counts_per_force > 0) || !(options_.counts_per_torque > 0)) {
    const std::string url = "http://" + options_.host + ":" + std::to_string(options_.http_port) + "/netftapi2.xml";
    std::string xml;
    try {
      xml = HttpGet(Resolve(options_.host, options_.http_port, name), options_.host, "/netftapi2.xml",
                    options_.timeout_s, url);
    } catch (const std::exception& e) {
      throw std::runtime_error(name + ": cannot read the counts per force and torque: " + e.what() +
                               " (give them with --force-counts CPF:CPT)");
    }
    std::string why;
    NetFtXmlCalibration calibration;
    if (!ParseNetFtXml(xml, &calibration, &why)) throw std::runtime_error(name + ": " + url + ": " + why);
    options_.counts_per_force = calibration.counts_per_force;
    options_.counts_per_torque = calibration.counts_per_torque;
    options_.force_unit = calibration.force_unit.name;
    options_.torque_unit = calibration.torque_unit.name;
  }
  reader_->cpf = options_.counts_per_force;
  reader_->cpt = options_.counts_per_torque;
  reader_->max_preload_n = options_.max_preload_n;
  const sockaddr_in addr = Resolve(options_.host, options_.port, name);
  reader_->fd = socket(AF_INET, SOCK_DGRAM | SOCK_CLOEXEC, 0);
  if (reader_->fd < 0) throw std::runtime_error(name + ": socket: " + std::strerror(errno));
  auto fail = [&](const std::string& what) {
    close(reader_->fd);
    reader_->fd = -1;
    throw std::runtime_error(name + ": " + what);
  };
  if (connect(reader_->fd, reinterpret_cast<const sockaddr*>(&addr), sizeof addr) != 0)
    fail(std::string("connect: ") + std::strerror(errno));
  // one record asked for, answered within the timeout
  uint8_t request[8];
  NetFtRequest(request, kCommandRealtime, 1);
  send(reader_->fd, request, sizeof request, MSG_NOSIGNAL);
  const auto deadline = SteadyClock::now() + std::chrono::duration_cast<SteadyClock::duration>(
                                                 std::chrono::duration<double>(options_.timeout_s));
  uint8_t record[64];
  ssize_t got = -1;
  while (got != static_cast<ssize_t>(kRecordBytes) && WaitFor(reader_->fd, POLLIN, deadline))
    got = recv(reader_->fd, record, sizeof record, 0);  // (a refused port shows here as ECONNREFUSED)
  if (got != static_cast<ssize_t>(kRecordBytes))
    fail("no RDT record within " + std::to_string(options_.timeout_s) + " s (is the sensor on, and its address right?)");
  reader_->Record(record);
  if (!reader_->error.empty()) fail(reader_->error + " (before streaming)");
  reader_->have_sequence = false;  // (a sensor may number a new stream afresh)
  NetFtRequest(request, kCommandRealtime, 0);
  send(reader_->fd, request, sizeof request, MSG_NOSIGNAL);
  std::thread([reader = reader_] { reader->Run(); }).detach();
}

NetFtForce::~NetFtForce() {
  {
    std::unique_lock<std::mutex> lock(reader_->mutex);
    reader_->quit = true;
    reader_->changed.wait_for(lock, std::chrono::seconds(1), [this] { return reader_->finished; });
  }
  uint8_t request[8];
  NetFtRequest(request, kCommandStop, 0);
  send(reader_->fd, request, sizeof request, MSG_NOSIGNAL);
  std::lock_guard<std::mutex> lock(reader_->mutex);
  if (reader_->finished) close(reader_->fd);  // (else the reader still polls it: it stays open)
}

std::string NetFtForce::Name() const { return "netft:" + options_.host + ":" + std::to_string(options_.port); }

ForceReading NetFtForce::Latest() {
  std::lock_guard<std::mutex> lock(reader_->mutex);
  return reader_->Snapshot();
}

double NetFtForce::max_check_gap_s() const {
  std::lock_guard<std::mutex> lock(reader_->mutex);
  // the gap still open counts too: a reader starved right now has not recorded it yet
  const double open = reader_->finished ? 0.0
                                        : std::chrono::duration<double>(SteadyClock::now() - reader_->last_check).count();
  return std::max(reader_->max_check_gap_s, open);
}

Eigen::Matrix<double, 6, 1> NetFtForce::bias() const {
  std::lock_guard<std::mutex> lock(reader_->mutex);
  return reader_->last_tare;
}

bool NetFtForce::last_tare_refused() const {
  std::lock_guard<std::mutex> lock(reader_->mutex);
  return reader_->tare_refused;
}

void NetFtForce::SetMonitor(Monitor monitor) {
  std::lock_guard<std::mutex> lock(reader_->monitor_mutex);
  reader_->monitor = std::move(monitor);
}

bool NetFtForce::Bias(std::string* why) {
  std::unique_lock<std::mutex> lock(reader_->mutex);
  const int generation = reader_->bias_generation;
  reader_->bias_sum.setZero();
  reader_->bias_have = 0;
  reader_->bias_wanted = std::max(1u, options_.bias_samples);
  const double limit_s = options_.timeout_s + 0.005 * options_.bias_samples;
  const bool done = reader_->changed.wait_for(lock, std::chrono::duration<double>(limit_s), [&] {
    return reader_->bias_generation != generation || reader_->finished;
  });
  if (done && reader_->bias_generation != generation) {
    if (!reader_->tare_refused) return true;
    if (why) {
      const Eigen::Vector3d f = reader_->last_tare.head<3>();
      char s[480];
      std::snprintf(s, sizeof s,
                    "%s: the start tare found %.3f N (%.3f, %.3f, %.3f) on the sensor, above the %.3f N allowed: a "
                    "load the tare would hide (the tool pressing on the object, or the sensor's own offset); free the "
                    "tool, or bias the sensor with the tool free (its web page), or allow a larger preload",
                    Name().c_str(), f.norm(), f.x(), f.y(), f.z(), options_.max_preload_n);
      *why = s;
    }
    return false;
  }
  reader_->bias_wanted = 0;
  if (why)
    *why = Name() + ": bias not done within " + std::to_string(limit_s) + " s (" +
           std::to_string(reader_->bias_have) + " of " + std::to_string(options_.bias_samples) + " samples)" +
           (reader_->error.empty() ? "" : " (" + reader_->error + ")");
  return false;
}

}  // namespace softservo::rig
