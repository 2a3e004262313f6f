#include "tools/scenario_keys_command.h"

#include <fstream>
#include <iostream>
#include <memory>
#include <sstream>

#include "io/run_output.h"
#include "scenario/scenario_keys.h"

namespace softservo {
namespace {

int WriteDocs(const std::string& file) {
  std::ifstream in(file, std::ios::binary);
  if (!in) {
    std::cerr << "softservo scenario-keys: cannot read " << file << "\n";
    return 3;
  }
  std::stringstream text;
  text << in.rdbuf();
  try {
    io::WriteFileAtomic(file, WithScenarioKeysTable(text.str()));
  } catch (const std::exception& e) {
    std::cerr << "softservo scenario-keys: " << file << ": " << e.what() << "\n";
    return 3;
  }
  return 0;
}

}  // namespace

void AddScenarioKeysCommand(CLI::App& app) {
  auto docs = std::make_shared<std::string>();
  CLI::App* cmd = app.add_subcommand(
      "scenario-keys", "Print the scenario key table (Markdown), or write it into docs/scenario.md (--docs)");
  cmd->add_option("--docs", *docs, "Markdown file whose key table (between its markers) is replaced");
  cmd->callback([docs] {
    if (docs->empty()) {
      std::cout << ScenarioKeysMarkdown();
      return;
    }
    if (const int code = WriteDocs(*docs); code != 0) throw CLI::RuntimeError(code);
  });
}

}  // namespace softservo
