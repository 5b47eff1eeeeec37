#include "tools/progress_bar.h"

#include <unistd.h>

#include <algorithm>

namespace meshattn::tools {

ProgressBar::ProgressBar(std::FILE* out)
    : out_(out), tty_(::isatty(::fileno(out)) != 0), start_(std::chrono::steady_clock::now()) {}

ProgressBar::~ProgressBar() { finish(); }

void ProgressBar::update(std::string_view stage, double fraction) {
  const auto now = std::chrono::steady_clock::now();
  const bool new_stage = stage != stage_;
  if (!new_stage && now - last_draw_ < std::chrono::milliseconds(50) && fraction < 1.0) return;
  last_draw_ = now;
  const double seconds = std::chrono::duration<double>(now - start_).count();
  if (!tty_) {
    if (new_stage) std::fprintf(out_, "[%6.2fs] %.*s\n", seconds, static_cast<int>(stage.size()), stage.data());
    stage_ = std::string(stage);
    return;
  }
  stage_ = std::string(stage);
  const int width = 30;
  const int filled = static_cast<int>(std::clamp(fraction, 0.0, 1.0) * width + 0.5);
  std::fprintf(out_, "\r%-18s [%s%s] %3d%% %6.2fs", stage_.c_str(), std::string(filled, '#').c_str(),
               std::string(width - filled, ' ').c_str(), static_cast<int>(fraction * 100 + 0.5), seconds);
  std::fflush(out_);
}

void ProgressBar::finish() {
  if (finished_) return;
  finished_ = true;
  if (tty_ && !stage_.empty()) std::fprintf(out_, "\n");
}

}  // namespace meshattn::tools
