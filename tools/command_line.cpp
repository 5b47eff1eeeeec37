#include "tools/command_line.h"

#include <cmath>
#include <iostream>
#include <sstream>

#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"

namespace meshattn::tools {
namespace {

// The value as the user typed it, bounded and with control characters shown as '?'.
std::string quoted(std::string_view v) {
  std::string out = "\"";
  for (char c : v.substr(0, 80)) out += (c >= 0x20 && c < 0x7f) ? c : '?';
  if (v.size() > 80) out += "...";
  return out + "\"";
}

template <typename T>
std::function<absl::Status(std::string_view)> integerSetter(T* target, const char* type) {
  return [target, type](std::string_view v) -> absl::Status {
    T parsed{};
    if (!absl::SimpleAtoi(absl::string_view(v.data(), v.size()), &parsed)) {
      return absl::InvalidArgumentError(absl::StrCat(quoted(v), " is not ", type));
    }
    if (target) *target = parsed;
    return absl::OkStatus();
  };
}

std::string numberText(double v) {
  std::ostringstream s;
  s << v;
  return s.str();
}

}  // namespace

CommandLine::CommandLine(std::string program, std::string synopsis, std::string description)
    : program_(std::move(program)), synopsis_(std::move(synopsis)), description_(std::move(description)) {}

std::string CommandLine::canonical(std::string_view name) {
  std::string out(name);
  for (char& c : out) c = c == '_' ? '-' : c;
  return out;
}

CommandLine& CommandLine::add(Option option) {
  const std::string key = canonical(option.name);
  option.name = key;
  index_[key] = options_.size();
  options_.push_back(std::move(option));
  return *this;
}

CommandLine& CommandLine::flag(const std::string& name, bool* target, std::string help) {
  Option o{name, "", std::move(help), target && *target ? "true" : "", true, nullptr};
  o.set = [target](std::string_view v) -> absl::Status {
    if (v != "true" && v != "false") {
      return absl::InvalidArgumentError(absl::StrCat(quoted(v), " is not true or false"));
    }
    if (target) *target = v == "true";
    return absl::OkStatus();
  };
  return add(std::move(o));
}

CommandLine& CommandLine::option(const std::string& name, std::string* target, std::string help) {
  Option o{name, "TEXT", std::move(help), target && !target->empty() ? *target : "", false, nullptr};
  o.set = [target](std::string_view v) -> absl::Status {
    if (target) *target = std::string(v);
    return absl::OkStatus();
  };
  return add(std::move(o));
}

CommandLine& CommandLine::option(const std::string& name, int* target, std::string help) {
  return add(
      {name, "N", std::move(help), target ? std::to_string(*target) : "", false, integerSetter(target, "an integer")});
}

CommandLine& CommandLine::option(const std::string& name, int64_t* target, std::string help) {
  return add(
      {name, "N", std::move(help), target ? std::to_string(*target) : "", false, integerSetter(target, "an integer")});
}

CommandLine& CommandLine::option(const std::string& name, double* target, std::string help) {
  Option o{name, "X", std::move(help), target ? numberText(*target) : "", false, nullptr};
  o.set = [target](std::string_view v) -> absl::Status {
    double parsed = 0;
    if (!absl::SimpleAtod(absl::string_view(v.data(), v.size()), &parsed) || !std::isfinite(parsed)) {
      return absl::InvalidArgumentError(absl::StrCat(quoted(v), " is not a finite number"));
    }
    if (target) *target = parsed;
    return absl::OkStatus();
  };
  return add(std::move(o));
}

CommandLine& CommandLine::repeated(const std::string& name, std::vector<std::string>* target, std::string help) {
  Option o{name, "TEXT", std::move(help), "", false, nullptr};
  o.set = [target](std::string_view v) -> absl::Status {
    if (target) target->emplace_back(v);
    return absl::OkStatus();
  };
  return add(std::move(o));
}

CommandLine& CommandLine::custom(const std::string& name, std::string value_name,
                                 std::function<absl::Status(std::string_view)> set, std::string help,
                                 std::string default_text) {
  return add({name, std::move(value_name), std::move(help), std::move(default_text), false, std::move(set)});
}

absl::Status CommandLine::parse(int argc, const char* const* argv) {
  return parse(std::vector<std::string>(argv + (argc > 0 ? 1 : 0), argv + argc));
}

absl::Status CommandLine::parse(const std::vector<std::string>& args) {
  for (size_t i = 0; i < args.size(); ++i) {
    const std::string& a = args[i];
    if (a == "--") {
      positional_.insert(positional_.end(), args.begin() + static_cast<std::ptrdiff_t>(i) + 1, args.end());
      break;
    }
    if (a == "--help" || a == "-h") {
      help_ = true;
      continue;
    }
    if (a.size() < 3 || a.compare(0, 2, "--") != 0) {
      positional_.push_back(a);
      continue;
    }
    const size_t eq = a.find('=');
    const std::string name = canonical(std::string_view(a).substr(2, eq == std::string::npos ? a.npos : eq - 2));
    auto it = index_.find(name);
    if (it == index_.end()) {
      return absl::InvalidArgumentError(
          absl::StrCat("unknown option ", quoted("--" + name), " (--help lists the options)"));
    }
    const Option& o = options_[it->second];
    std::string value;
    if (eq != std::string::npos) {
      value = a.substr(eq + 1);
    } else if (o.is_flag) {
      value = "true";
    } else if (i + 1 < args.size()) {
      value = args[++i];
    } else {
      return absl::InvalidArgumentError(absl::StrCat("--", name, " needs a value (", o.value_name, ")"));
    }
    if (absl::Status s = o.set(value); !s.ok()) {
      return absl::InvalidArgumentError(absl::StrCat("--", name, ": ", s.message()));
    }
    values_[name] = value;
  }
  return absl::OkStatus();
}

std::optional<int> CommandLine::parseOrExit(int argc, const char* const* argv) {
  const absl::Status s = parse(argc, argv);
  if (help_) {
    std::cout << usage();
    return 0;
  }
  if (!s.ok()) {
    std::cerr << program_ << ": " << s.message() << "\n" << usage();
    return 2;
  }
  return std::nullopt;
}

bool CommandLine::has(const std::string& name) const { return values_.count(canonical(name)) > 0; }

std::string CommandLine::value(const std::string& name) const {
  auto it = values_.find(canonical(name));
  return it == values_.end() ? std::string() : it->second;
}

std::string CommandLine::usage() const {
  std::ostringstream out;
  out << "usage: " << program_ << " " << synopsis_ << "\n";
  if (!description_.empty()) out << description_ << "\n";
  if (!options_.empty()) out << "options:\n";
  for (const Option& o : options_) {
    std::string head = "  --" + o.name + (o.is_flag ? "" : " " + o.value_name);
    if (head.size() < 28) head.resize(28, ' ');
    out << head << " " << o.help;
    if (!o.default_text.empty()) out << " (default " << o.default_text << ")";
    out << "\n";
  }
  out << "  --help                       this text\n";
  return out.str();
}

}  // namespace meshattn::tools
