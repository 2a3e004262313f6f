// `--force netft:HOST[:PORT]`: an ATI Net F/T, spoken to directly (its RDT interface over
// UDP, its netftapi2.xml over HTTP), read on its own thread. POSIX sockets only.
//
// ViSP's vpForceTorqueAtiNetFTSensor is not used: its receive has no timeout (an absent or
// silent sensor hangs it), it hides the records' sequence numbers, and its stopStreaming
// sends an uninitialised buffer. So:
//   * the counts per force and per torque come from the sensor's netftapi2.xml (cfgcpf,
//     cfgcpt; HTTP, within the timeout) unless given (--force-counts CPF:CPT);
//   * the constructor asks for one record (RDT command 2, sample count 1) and waits at
//     most `timeout_s`: an absent sensor is an error, not a hang; then it starts the
//     streaming (command 2, sample count 0: until stopped);
//   * a reader thread polls the socket (10 ms): each record is published with its arrival
//     time and handed to the monitor (rig/force_source.h), the monitor hears the latest
//     reading again after every silent poll; gaps in the records' RDT sequence numbers
//     are counted as lost; a record with a non-zero status word is a sensor failure;
//   * the destructor stops the reader and sends the RDT stop {0x1234, 0x0000, 0}.
// Bias() averages the next `bias_samples` records on the reader and subtracts them from
// every later reading; it waits at most timeout_s + 5 ms per sample.
#pragma once

#include <cstdint>
#include <memory>
#include <optional>
#include <string>

#include "rig/force_source.h"

namespace softservo::rig {

struct NetFtOptions {
  std::string host;
  int port = 49152;          // the Net F/T's RDT port (UDP)
  int http_port = 80;        // its web server (netftapi2.xml)
  double timeout_s = 0.5;    // [s] for the HTTP read, the probe and Bias()
  unsigned bias_samples = 50;
  // counts per N and per N m; 0: read from netftapi2.xml
  double counts_per_force = 0;
  double counts_per_torque = 0;
};

// "netft:HOST" or "netft:HOST:PORT" (PORT 1-65535); nullopt with the reason in *why
// when `spec` is not of that form.
std::optional<NetFtOptions> ParseNetFtSpec(const std::string& spec, std::string* why = nullptr);
// "CPF:CPT" (both > 0) into options; false with the reason in *why.
bool ParseNetFtCounts(const std::string& spec, NetFtOptions& options, std::string* why);

// An RDT request: header 0x1234, command, sample count, big-endian (Net F/T manual, RDT).
void NetFtRequest(uint8_t out[8], uint16_t command, uint32_t samples);

// cfgcpf and cfgcpt of a netftapi2.xml document; false with the reason when either is
// missing or not a positive number.
bool ParseNetFtXmlCounts(const std::string& xml, double* counts_per_force, double* counts_per_torque,
                         std::string* why);

class NetFtForce final : public ForceSource {
 public:
  // Throws std::runtime_error (naming the sensor and what failed) when the counts cannot
  // be read or the sensor does not answer within the timeout.
  explicit NetFtForce(NetFtOptions options);
  ~NetFtForce() override;
  NetFtForce(const NetFtForce&) = delete;
  NetFtForce& operator=(const NetFtForce&) = delete;

  std::string Name() const override;
  ForceReading Latest() override;
  bool Bias(std::string* why) override;
  void SetMonitor(Monitor monitor) override;

  const NetFtOptions& options() const { return options_; }  // with the counts in use
  struct Reader;  // the thread's state (rig/netft_force.cc)

 private:
  NetFtOptions options_;
  std::shared_ptr<Reader> reader_;
};

}  // namespace softservo::rig
