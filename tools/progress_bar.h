// ProgressBar: a one-line terminal progress bar for CLI tools ("eigenpairs [#####     ] 52% 1.2s").
// Redraws in place on a TTY; elsewhere (logs, CI) prints one line per stage change and, for a
// stage with a detail ("loss 0.012"), one per tenth done. With a detail the bar shows the ETA.
#pragma once

#include <chrono>
#include <cstdio>
#include <string>
#include <string_view>

namespace meshattn::tools {

class ProgressBar {
 public:
  explicit ProgressBar(std::FILE* out = stderr);
  ~ProgressBar();
  // Stage name and fraction in [0, 1]; cheap to call often (redraws at most every 50 ms).
  void update(std::string_view stage, double fraction);
  // The same with a detail shown after the bar, and the estimated time left in the stage.
  void update(std::string_view stage, double fraction, std::string_view detail);
  void finish();

 private:
  std::FILE* out_;
  bool tty_;
  std::string stage_;
  std::chrono::steady_clock::time_point start_, last_draw_, stage_start_;
  int printed_tenth_ = -1;
  bool finished_ = false;
};

}  // namespace meshattn::tools
