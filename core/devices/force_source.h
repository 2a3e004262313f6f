// A device interface of the loop's edge: the force/torque sensor, as a rig needs it: the latest reading and its age.
// Eigen only. Implementations: the ATI Net F/T (rig/netft_force.h), the virtual lab's
// sensor on the simulated object (sim/virtual_lab.h).
//
// A source reads on its own (a reader thread, a socket with a timeout): Latest() never
// blocks. A sensor that falls silent shows as a growing age; one that never answered
// as no reading at all (valid = false with the reason) — never as a hang. A source with
// a reader thread hands every reading to its monitor (the safety layer's force rules,
// which stop the arm from that thread), and the latest one again whenever it has heard
// nothing for a few milliseconds (so a silent sensor is seen without the loop).
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <functional>
#include <string>

namespace softservo {

struct ForceReading {
  bool valid = false;        // false: no reading yet, or the sensor failed (see error)
  std::string error;         // why (when !valid)
  Eigen::Vector3d force_n = Eigen::Vector3d::Zero();    // [N], biased (tared); the sensor's frame (the loop and
                                                        // the safety layer use its norm)
  Eigen::Vector3d torque_nm = Eigen::Vector3d::Zero();  // [N m], biased, sensor frame
  double age_s = 0;          // [s] since the reading arrived (wall clock; 0 for a simulated source)
  int64_t count = 0;         // readings received so far
  int64_t lost = 0;          // readings the sensor sent that never arrived (gaps in its sequence numbers)
};

class ForceSource {
 public:
  virtual ~ForceSource() = default;
  virtual std::string Name() const = 0;  // "netft:ADDR", "virtual"
  // The latest reading. Never blocks, never throws.
  virtual ForceReading Latest() = 0;
  // Tares the sensor on its current readings (the tool in contact at rest). Returns
  // false with the reason when the sensor does not answer within its timeout.
  virtual bool Bias(std::string* why) = 0;
  // Sets (or, with nullptr, removes) the monitor; once it returns, the previous monitor
  // is not running and is never called again. A source without a reader thread (the
  // virtual sensor, read once a frame) never calls it.
  using Monitor = std::function<void(const ForceReading&)>;
  virtual void SetMonitor(Monitor monitor) { (void)monitor; }
};

}  // namespace softservo
