// `--force netft:HOST[:PORT]`: an ATI Net F/T over ViSP's vpForceTorqueAtiNetFTSensor
// (rig/netft_force.cc, the only file with its header), read on its own thread.
//
// ViSP's startStreaming() blocks forever when no sensor answers, and waitForNewData()
// once the sensor falls silent (its UDP receive has no timeout). So:
//   * the constructor first asks the sensor for one RDT record on a socket of its own
//     and waits at most `timeout_s`: an absent sensor is an error, not a hang;
//   * a reader thread (started once, not per frame) runs ViSP's streaming and publishes
//     each record with its arrival time: Latest() never blocks, a silent sensor shows as
//     a growing age (the safety layer stops the arm past its timeout);
//   * the destructor wakes a reader blocked in ViSP's receive with a datagram of its own
//     to ViSP's socket (an RDT record with an error status, which ViSP throws on) and
//     joins it.
// Bias() runs ViSP's bias(n) on the reader and waits for it at most `timeout_s`.
#pragma once

#include <memory>
#include <optional>
#include <string>

#include "rig/force_source.h"

namespace softservo::rig {

struct NetFtOptions {
  std::string host;
  int port = 49152;                  // the Net F/T's RDT port
  double timeout_s = 0.5;            // [s] for the probe and Bias()
  unsigned bias_samples = 50;
  unsigned long counts_per_force = 1000000;      // the NetBox's calibration (its web page)
  unsigned long counts_per_torque = 1000000000;
};

// "netft:HOST" or "netft:HOST:PORT"; nullopt when `spec` is not of that form.
std::optional<NetFtOptions> ParseNetFtSpec(const std::string& spec);

class NetFtForce final : public ForceSource {
 public:
  // Throws std::runtime_error when the sensor does not answer within the timeout.
  explicit NetFtForce(NetFtOptions options);
  ~NetFtForce() override;
  NetFtForce(const NetFtForce&) = delete;
  NetFtForce& operator=(const NetFtForce&) = delete;

  std::string Name() const override;
  ForceReading Latest() override;
  bool Bias(std::string* why) override;

  struct Reader;  // the thread's state (rig/netft_force.cc)

 private:
  NetFtOptions options_;
  std::shared_ptr<Reader> reader_;
};

}  // namespace softservo::rig
