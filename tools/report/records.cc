#include "tools/report/records.h"

#include <algorithm>

namespace softservo::report {

namespace {

// Every RunStatus, in the order of the report's tables.
constexpr RunStatus kRunStatuses[] = {RunStatus::kConverged, RunStatus::kTimeout,     RunStatus::kStalled,
                                      RunStatus::kForceLimit,
                                      RunStatus::kDiverged,  RunStatus::kUnstable,    RunStatus::kSensingLost,
                                      RunStatus::kError,     RunStatus::kSafetyStop,  RunStatus::kKilled,
                                      RunStatus::kRefused};

}  // namespace

const std::vector<std::string>& KnownStatuses() {
  static const std::vector<std::string> kStatuses = [] {
    std::vector<std::string> names;
    for (const RunStatus s : kRunStatuses) names.push_back(RunStatusName(s));
    names.push_back("crashed");  // the sweep's records (docs/sweep.md)
    return names;
  }();
  return kStatuses;
}

std::optional<RunStatus> ParseRunStatus(const std::string& name) { return ValueNamed(kRunStatusNames, name); }

bool LoopRan(std::optional<RunStatus> s) {
  return s == RunStatus::kConverged || s == RunStatus::kTimeout || s == RunStatus::kDiverged ||
         s == RunStatus::kForceLimit || s == RunStatus::kSensingLost || s == RunStatus::kStalled;
}

size_t RankIn(const std::vector<std::string>& order, const std::string& value) {
  return static_cast<size_t>(std::find(order.begin(), order.end(), value) - order.begin());
}

bool OrderedLess(const std::vector<std::string>& order, const std::string& a, const std::string& b) {
  const size_t ra = RankIn(order, a), rb = RankIn(order, b);
  return ra != rb ? ra < rb : a < b;
}

}  // namespace softservo::report
