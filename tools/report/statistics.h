// Statistics: Table I's cells (case x controller, and split by the other labels) and
// Fig. 7's (one per configuration) from the collected runs, in the paper's order.
#pragma once

#include <vector>

#include "tools/report/records.h"

namespace softservo::report {

Stats ComputeStats(const std::vector<double>& values);

Report ComputeReport(RunSet set);

}  // namespace softservo::report
