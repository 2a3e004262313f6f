#include "tools/io/output_folder.h"

#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <iostream>
#include <system_error>

namespace softservo::io {

namespace fs = std::filesystem;

namespace {

int ClearOldResult(const OutputFolder& spec, const fs::path& out) {
  std::vector<std::string> names{"summary.json"};
  for (const std::string& n : spec.result_files)
    if (n != "summary.json") names.push_back(n);
  for (const std::string& name : names) {
    std::error_code ec;
    fs::remove(out / name, ec);
    if (ec) {
      std::cerr << spec.command << ": --overwrite: cannot remove " << (out / name).string() << ": " << ec.message()
                << "\n";
      return 3;
    }
  }
  return 0;
}

}  // namespace

int PrepareOutputFolder(const OutputFolder& spec, const fs::path& out, bool overwrite) {
  if (fs::exists(out / "summary.json") && !overwrite) {
    std::cerr << spec.command << ": " << out.string() << " already holds a " << spec.what << " (summary.json); "
              << spec.refusal_hint << "\n";
    return 2;
  }
  std::error_code ec;
  fs::create_directories(out, ec);
  if (ec) {
    std::cerr << spec.command << ": cannot create " << out.string() << ": " << ec.message() << "\n";
    return 3;
  }
  if (::access(out.c_str(), W_OK | X_OK) != 0) {
    std::cerr << spec.command << ": cannot write into " << out.string() << ": " << std::strerror(errno)
              << "; nothing written\n";
    return 3;
  }
  return overwrite ? ClearOldResult(spec, out) : 0;
}

}  // namespace softservo::io
