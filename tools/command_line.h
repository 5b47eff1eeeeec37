// CommandLine: the one argument parser of every meshattn executable.
//
//   PROGRAM [--name value | --name=value | --flag | --flag=true|false] ... [positional ...] [-- ...]
//
// Every option is declared before parsing with its help text, and usually a typed target whose
// value before parsing is the default that --help shows. '-' and '_' are the same in names
// ("--job-timeout", "--job_timeout"). Parsing names the first problem, as INVALID_ARGUMENT: an
// undeclared option, a missing value, a value that is not of the option's type, a flag given a
// value other than true or false. Everything after `--` is positional.
//
//   CommandLine cl("meshattn-operators", "MESH [options]", "Computes the operators of a mesh.");
//   cl.option("k", &k, "eigenpairs");
//   cl.flag("robust", &robust, "intrinsic Delaunay operators");
//   if (std::optional<int> exit = cl.parseOrExit(argc, argv)) return *exit;
#pragma once

#include <cstdint>
#include <functional>
#include <map>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "absl/status/status.h"

namespace meshattn::tools {

class CommandLine {
 public:
  // `synopsis` follows the program name in the usage line; `description` is printed under it.
  CommandLine(std::string program, std::string synopsis, std::string description = "");

  // A boolean option: "--name" sets it, "--name=false" clears it.
  CommandLine& flag(const std::string& name, bool* target, std::string help);
  // Options with a value. A null target declares the option for has() / value() only.
  CommandLine& option(const std::string& name, std::string* target, std::string help);
  CommandLine& option(const std::string& name, int* target, std::string help);
  CommandLine& option(const std::string& name, int64_t* target, std::string help);
  CommandLine& option(const std::string& name, double* target, std::string help);
  // An option that may be given more than once; every value is appended.
  CommandLine& repeated(const std::string& name, std::vector<std::string>* target, std::string help);
  // An option whose value `set` parses (an error from it names the option).
  CommandLine& custom(const std::string& name, std::string value_name,
                      std::function<absl::Status(std::string_view)> set, std::string help,
                      std::string default_text = "");

  // Parses args (the program name excluded). On error the targets parsed so far keep their values.
  absl::Status parse(const std::vector<std::string>& args);
  absl::Status parse(int argc, const char* const* argv);
  // For main(): parses; --help prints the usage to stdout (exit 0), an error prints the message and
  // the usage to stderr (exit 2); nullopt when the program should go on.
  std::optional<int> parseOrExit(int argc, const char* const* argv);

  bool helpRequested() const { return help_; }
  bool has(const std::string& name) const;           // given on the command line
  std::string value(const std::string& name) const;  // its last value ("true" for a flag); "" if absent
  const std::vector<std::string>& positional() const { return positional_; }
  std::string usage() const;

 private:
  struct Option {
    std::string name, value_name, help, default_text;
    bool is_flag = false;
    std::function<absl::Status(std::string_view)> set;
  };
  CommandLine& add(Option option);
  static std::string canonical(std::string_view name);

  std::string program_, synopsis_, description_;
  std::vector<Option> options_;
  std::map<std::string, size_t> index_;        // canonical name -> options_
  std::map<std::string, std::string> values_;  // canonical name -> last value given
  std::vector<std::string> positional_;
  bool help_ = false;
};

}  // namespace meshattn::tools
