// Statistics: Table I's cells (case x controller, and split by the other labels) and
// Fig. 7's (one per configuration) from the collected runs, in the paper's order.
#pragma once

#include <utility>
#include <vector>

#include "tools/report/records.h"

namespace softservo::report {

Stats ComputeStats(const std::vector<double>& values);

// The 95 % Wilson score interval of a proportion k/n (Wilson 1927; Agresti & Coull 1998:
// it keeps its coverage near 95 % for small n where the normal interval does not, and
// stays inside [0, 1]); NaN for n = 0.
std::pair<double, double> WilsonInterval(int k, int n);

// A run's margin to the stall rule: /loop/stall_time_s over its longest stretch without
// progress (infinite for none); NaN when either is unknown.
double StallMargin(const RunRecord& run);

Report ComputeReport(RunSet set);

}  // namespace softservo::report
