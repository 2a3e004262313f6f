// `--force netft:HOST[:PORT]`: an ATI Net F/T, spoken to directly (its RDT interface over
// UDP, its netftapi2.xml over HTTP), read on its own thread. POSIX sockets only.
//
// ViSP's vpForceTorqueAtiNetFTSensor is not used: its receive has no timeout (an absent or
// silent sensor hangs it), it hides the records' sequence numbers, and its stopStreaming
// sends an uninitialised buffer. So:
//   * the counts per force and per torque come from the sensor's netftapi2.xml (cfgcpf,
//     cfgcpt; HTTP, within the timeout) unless given (--force-counts CPF:CPT, per N and
//     per N m). They count per the sensor's configured units (its force unit cfgfu and
//     torque unit cfgtu, codes of the Net F/T manual's configuration table, named in
//     scfgfu / scfgtu): read and converted to counts per N and per N m (a sensor set to
//     lbf would read 4.45 times low otherwise); an unknown unit, or a name that
//     contradicts its code, is refused;
//   * the constructor asks for one record (RDT command 2, sample count 1) and waits at
//     most `timeout_s`: an absent sensor is an error, not a hang; then it starts the
//     streaming (command 2, sample count 0: until stopped);
//   * a reader thread polls the socket (10 ms): each record is published with its arrival
//     time and handed to the monitor (core/devices/force_source.h), the monitor hears the latest
//     reading again after every silent poll; gaps in the records' RDT sequence numbers
//     are counted as lost; a record with a non-zero status word is a sensor failure (the
//     reading invalid from then on, naming the status: the monitor stops the arm); a
//     fault in the probe's record is an error of the constructor;
//   * the destructor stops the reader and sends the RDT stop {0x1234, 0x0000, 0}.
// Bias() averages the next `bias_samples` records on the reader and subtracts them from
// every later reading; it waits at most timeout_s + 5 ms per sample. The tare removes
// whatever load the sensor carries then (the sensor's own offset unless it was biased on
// its web page, the stick's weight, a contact preload): a tare whose force exceeds
// `max_preload_n` is refused (the bias is not applied) and bias() keeps what was taken.
#pragma once

#include <cstdint>
#include <memory>
#include <optional>
#include <string>

#include "core/devices/force_source.h"

namespace softservo::rig {

struct NetFtOptions {
  std::string host;
  int port = 49152;          // the Net F/T's RDT port (UDP)
  int http_port = 80;        // its web server (netftapi2.xml)
  double timeout_s = 0.5;    // [s] for the HTTP read, the probe and Bias()
  unsigned bias_samples = 50;
  // counts per N and per N m; 0: read from netftapi2.xml (then converted from the
  // sensor's units, which force_unit / torque_unit name)
  double counts_per_force = 0;
  double counts_per_torque = 0;
  std::string force_unit = "N", torque_unit = "N-m";  // the sensor's units (netftapi2.xml)
  double max_preload_n = 2.0;  // [N] Bias() refuses a tare of a larger |F| (inf: no limit)
};

// A unit of the Net F/T's configuration (netftapi2.xml cfgfu / cfgtu codes, scfgfu /
// scfgtu names; the Net F/T manual's configuration table), with its size in SI.
struct NetFtUnit {
  int code;
  const char* name;  // as the manual writes it
  double si;         // [N] or [N m] per unit
};
// 1 lbf = 0.45359237 kg x 9.80665 m/s^2 (exact); 1 kgf = 9.80665 N; 1 in = 0.0254 m
inline constexpr double kNewtonsPerLbf = 4.4482216152605;
inline constexpr NetFtUnit kNetFtForceUnits[] = {
    {1, "lbf", kNewtonsPerLbf}, {2, "N", 1.0},          {3, "klbf", 1e3 * kNewtonsPerLbf},
    {4, "kN", 1e3},             {5, "kgf", 9.80665},    {6, "gf", 9.80665e-3}};
inline constexpr NetFtUnit kNetFtTorqueUnits[] = {
    {1, "lbf-in", kNewtonsPerLbf * 0.0254}, {2, "lbf-ft", kNewtonsPerLbf * 0.3048}, {3, "N-m", 1.0},
    {4, "N-mm", 1e-3},                      {5, "kgf-cm", 9.80665e-2},              {6, "kN-m", 1e3}};

// What netftapi2.xml says of the counts: per N and per N m, and the sensor's units.
struct NetFtXmlCalibration {
  double counts_per_force = 0, counts_per_torque = 0;  // per N, per N m
  NetFtUnit force_unit{}, torque_unit{};
  double sensor_counts_per_force = 0, sensor_counts_per_torque = 0;  // cfgcpf, cfgcpt: per the sensor's units
};

// "netft:HOST" or "netft:HOST:PORT" (PORT 1-65535); nullopt with the reason in *why
// when `spec` is not of that form.
std::optional<NetFtOptions> ParseNetFtSpec(const std::string& spec, std::string* why = nullptr);
// "CPF:CPT" (both > 0) into options; false with the reason in *why.
bool ParseNetFtCounts(const std::string& spec, NetFtOptions& options, std::string* why);

// An RDT request: header 0x1234, command, sample count, big-endian (Net F/T manual, RDT).
void NetFtRequest(uint8_t out[8], uint16_t command, uint32_t samples);

// cfgcpf, cfgcpt and the units of a netftapi2.xml document: each unit from its code
// (cfgfu, cfgtu) and its name (scfgfu, scfgtu), either may be absent but not both, and
// they must agree; false with the reason (naming the key, what was expected and what
// came) when a count is missing or not a positive number or a unit is unknown.
bool ParseNetFtXml(const std::string& xml, NetFtXmlCalibration* out, std::string* why);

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
  // The last tare taken [N], [N m] (zero before any); also a refused one.
  Eigen::Matrix<double, 6, 1> bias() const;
  // Whether the last Bias() measured a force above max_preload_n (and so applied nothing).
  bool last_tare_refused() const;
  // The longest wall time [s] between two of the reader's checks (each runs the monitor on
  // the latest reading: its age against the timeout), the gap still open included,
  // nominally the 10 ms poll; longer when the reader thread could not run (a loaded
  // machine). A silent sensor is stopped within the timeout plus this (or, by the frame's
  // own check, plus one frame).
  double max_check_gap_s() const;
  struct Reader;  // the thread's state (rig/netft_force.cc)

 private:
  NetFtOptions options_;
  std::shared_ptr<Reader> reader_;
};

}  // namespace softservo::rig
