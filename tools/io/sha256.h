// SHA-256 (FIPS 180-4), for config hashes in run summaries.
#pragma once

#include <string>

namespace softservo::io {

std::string Sha256Hex(const std::string& data);

}  // namespace softservo::io
