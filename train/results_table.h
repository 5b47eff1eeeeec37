// ResultsTable: one table of the evaluation (rows of models or variants, numeric columns), printed
// as JSON (for tools) and as Markdown (for docs/results.md) from the same numbers.
#pragma once

#include <string>
#include <vector>

namespace meshattn::train {

struct ResultsTable {
  std::string title;
  std::string command;               // how the table was made
  std::vector<std::string> columns;  // after the row label
  struct Row {
    std::string label;
    std::vector<double> values;  // one per column; NaN prints as "-"
  };
  std::vector<Row> rows;
  std::vector<std::string> notes;  // lines under the table

  std::string toJson() const;
  std::string toMarkdown() const;
};

}  // namespace meshattn::train
