#include "train/results_table.h"

#include <cmath>
#include <nlohmann/json.hpp>
#include <sstream>

#include "absl/strings/str_format.h"

namespace meshattn::train {

std::string ResultsTable::toJson() const {
  nlohmann::json j;
  j["title"] = title;
  j["command"] = command;
  j["columns"] = columns;
  j["rows"] = nlohmann::json::array();
  for (const Row& r : rows) {
    nlohmann::json values = nlohmann::json::object();
    for (size_t c = 0; c < columns.size() && c < r.values.size(); ++c) {
      values[columns[c]] = std::isfinite(r.values[c]) ? nlohmann::json(r.values[c]) : nlohmann::json(nullptr);
    }
    j["rows"].push_back({{"label", r.label}, {"values", values}});
  }
  j["notes"] = notes;
  return j.dump(2);
}

std::string ResultsTable::toMarkdown() const {
  std::ostringstream md;
  md << "### " << title << "\n\n| |";
  for (const std::string& c : columns) md << " " << c << " |";
  md << "\n|---|";
  for (size_t c = 0; c < columns.size(); ++c) md << "---:|";
  md << "\n";
  for (const Row& r : rows) {
    md << "| " << r.label << " |";
    for (size_t c = 0; c < columns.size(); ++c) {
      const double v = c < r.values.size() ? r.values[c] : NAN;
      if (!std::isfinite(v)) {
        md << " - |";
      } else if (std::abs(v) >= 1000 || v == std::round(v)) {
        md << absl::StrFormat(" %.0f |", v);
      } else if (std::abs(v) >= 0.1) {
        md << absl::StrFormat(" %.2f |", v);
      } else {
        md << absl::StrFormat(" %.3g |", v);
      }
    }
    md << "\n";
  }
  md << "\n";
  for (const std::string& n : notes) md << n << "\n";
  if (!notes.empty()) md << "\n";
  if (!command.empty()) md << "Made with `" << command << "`.\n";
  return md.str();
}

}  // namespace meshattn::train
