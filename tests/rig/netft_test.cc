// The ATI Net F/T adapter (rig/netft_force.h) against a fake RDT server on 127.0.0.1:
// readings in N, bias, a sensor that falls silent (a growing age, no hang) and an absent
// one (the constructor fails within its timeout).
#include <arpa/inet.h>
#include <gtest/gtest.h>
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <cstring>
#include <thread>

#include "rig/netft_force.h"

namespace softservo::rig {
namespace {

using std::chrono::steady_clock;

double Seconds(steady_clock::time_point since) {
  return std::chrono::duration<double>(steady_clock::now() - since).count();
}

// Answers RDT requests on 127.0.0.1: a start (command 2) streams records of `force_n`
// (1e6 counts per N, as ViSP's default) every millisecond until a stop (command 0), the
// sample count is reached, or `silent` is set.
class FakeNetFt {
 public:
  FakeNetFt() {
    fd_ = socket(AF_INET, SOCK_DGRAM, 0);
    sockaddr_in addr = {};
    addr.sin_family = AF_INET;
    addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    bind(fd_, reinterpret_cast<sockaddr*>(&addr), sizeof addr);
    socklen_t len = sizeof addr;
    getsockname(fd_, reinterpret_cast<sockaddr*>(&addr), &len);
    port_ = ntohs(addr.sin_port);
    thread_ = std::thread([this] { Run(); });
  }
  ~FakeNetFt() {
    quit_ = true;
    thread_.join();
    close(fd_);
  }
  int port() const { return port_; }
  std::atomic<double> fz{2.0};
  std::atomic<bool> silent{false};

 private:
  void Run() {
    sockaddr_in client = {};
    int64_t remaining = 0;
    bool streaming = false;
    uint32_t seq = 0;
    while (!quit_) {
      pollfd p = {fd_, POLLIN, 0};
      if (poll(&p, 1, 1) > 0) {
        uint8_t req[8];
        socklen_t len = sizeof client;
        if (recvfrom(fd_, req, sizeof req, 0, reinterpret_cast<sockaddr*>(&client), &len) == 8) {
          uint16_t cmd;
          uint32_t n;
          std::memcpy(&cmd, req + 2, 2);
          std::memcpy(&n, req + 4, 4);
          streaming = ntohs(cmd) == 2;
          remaining = ntohl(n) == 0 ? -1 : ntohl(n);
        }
      }
      if (!streaming || silent || remaining == 0) continue;
      if (remaining > 0) --remaining;
      uint8_t rec[36] = {};
      const uint32_t s = htonl(++seq);
      std::memcpy(rec, &s, 4);
      const int32_t counts[6] = {static_cast<int32_t>(htonl(static_cast<uint32_t>(500000))), 0,
                                 static_cast<int32_t>(htonl(static_cast<uint32_t>(fz * 1e6))), 0, 0, 0};
      std::memcpy(rec + 12, counts, sizeof counts);
      sendto(fd_, rec, sizeof rec, 0, reinterpret_cast<sockaddr*>(&client), sizeof client);
    }
  }

  int fd_ = -1, port_ = 0;
  std::atomic<bool> quit_{false};
  std::thread thread_;
};

NetFtOptions Local(int port) {
  NetFtOptions o;
  o.host = "127.0.0.1";
  o.port = port;
  o.timeout_s = 0.3;
  o.bias_samples = 10;
  return o;
}

ForceReading WaitForCount(NetFtForce& s, int64_t count) {
  ForceReading r = s.Latest();
  for (int i = 0; i < 2000 && r.count < count; ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(1));
    r = s.Latest();
  }
  return r;
}

TEST(NetFt, ParsesItsAddress) {
  EXPECT_EQ(ParseNetFtSpec("netft:192.168.1.1")->port, 49152);
  EXPECT_EQ(ParseNetFtSpec("netft:192.168.1.1:5000")->port, 5000);
  EXPECT_EQ(ParseNetFtSpec("netft:host:5000")->host, "host");
  EXPECT_FALSE(ParseNetFtSpec("netft:"));
  EXPECT_FALSE(ParseNetFtSpec("netft:h:99999"));
  EXPECT_FALSE(ParseNetFtSpec("virtual"));
}

TEST(NetFt, ReadingsAndBias) {
  FakeNetFt server;
  NetFtForce sensor(Local(server.port()));
  ForceReading r = WaitForCount(sensor, 5);
  ASSERT_TRUE(r.valid) << r.error;
  EXPECT_NEAR(r.force_n.x(), 0.5, 1e-9);
  EXPECT_NEAR(r.force_n.z(), 2.0, 1e-9);
  EXPECT_LT(r.age_s, 0.25);
  std::string why;
  ASSERT_TRUE(sensor.Bias(&why)) << why;
  server.fz = 3.0;
  const int64_t after = sensor.Latest().count + 20;
  r = WaitForCount(sensor, after);
  EXPECT_NEAR(r.force_n.x(), 0.0, 1e-9);
  EXPECT_NEAR(r.force_n.z(), 1.0, 1e-9);  // 3 N minus the 2 N bias
}

TEST(NetFt, SilentSensorAgesAndDoesNotHang) {
  FakeNetFt server;
  auto sensor = std::make_unique<NetFtForce>(Local(server.port()));
  ASSERT_TRUE(WaitForCount(*sensor, 3).valid);
  server.silent = true;
  std::this_thread::sleep_for(std::chrono::milliseconds(300));
  const ForceReading r = sensor->Latest();
  EXPECT_GT(r.age_s, 0.2);
  std::string why;
  const auto t0 = steady_clock::now();
  EXPECT_FALSE(sensor->Bias(&why));
  EXPECT_NE(why.find("bias not done"), std::string::npos) << why;
  EXPECT_LT(Seconds(t0), 2.0);
  const auto t1 = steady_clock::now();
  sensor.reset();  // the reader is blocked in ViSP's receive: woken, joined
  EXPECT_LT(Seconds(t1), 1.5);
}

TEST(NetFt, AbsentSensorTimesOut) {
  int port = 0;
  {
    FakeNetFt closed;  // a port that was free a moment ago, now with nobody behind it
    port = closed.port();
  }
  const auto t0 = steady_clock::now();
  EXPECT_THROW(NetFtForce sensor(Local(port)), std::runtime_error);
  EXPECT_LT(Seconds(t0), 1.5);
}

}  // namespace
}  // namespace softservo::rig
