// SHA-256 of a string, for config hashes in run summaries and scan-mesh cache keys
// (OpenSSL's libcrypto, Debian's libssl-dev; only digest.cc includes it).
#pragma once

#include <string>

namespace softservo::io {

// The SHA-256 (FIPS 180-4) of data, as 64 lowercase hex digits.
std::string Sha256Hex(const std::string& data);

}  // namespace softservo::io
