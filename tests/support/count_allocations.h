// Counts C++ heap allocations (global operator new) made while an AllocationCounter is
// alive. Link tests/support/count_allocations.cc into the test (it replaces the global
// operator new/delete). Allocations inside C libraries (malloc) are not seen.
#pragma once

#include <cstdint>

namespace softservo::testing {

void StartCountingAllocations();
int64_t StopCountingAllocations();  // allocations since the start

class AllocationCounter {
 public:
  AllocationCounter() { StartCountingAllocations(); }
  ~AllocationCounter() { StopCountingAllocations(); }
  int64_t count() { return StopCountingAllocations(); }
};

}  // namespace softservo::testing
