#include "tools/progress_bar.h"

#include <unistd.h>

#include <algorithm>

namespace meshattn::tools {

ProgressBar::ProgressBar(std::FILE* out)
    : out_(out), tty_(::isatty(::fileno(out)) != 0), start_(std::chrono::steady_clock::now()) {}

ProgressBar::~ProgressBar() { finish(); }

void ProgressBar::update(std::string_view stage, double fraction) { update(stage, fraction, {}); }

void ProgressBar::update(std::string_view stage, double fraction, std::string_view detail) {
  const auto now = std::chrono::steady_clock::now();
  const bool new_stage = stage != stage_;
  if (!new_stage && now - last_draw_ < std::chrono::milliseconds(50) && fraction < 1.0) return;
  last_draw_ = now;
  if (new_stage) {
    stage_start_ = now;
    printed_tenth_ = -1;
  }
  const double seconds = std::chrono::duration<double>(now - start_).count();
  const double in_stage = std::chrono::duration<double>(now - stage_start_).count();
  std::string eta;
  if (!detail.empty() && fraction > 0.0 && fraction < 1.0) {
    char buffer[32];
    const double left = in_stage * (1.0 - fraction) / fraction;
    std::snprintf(buffer, sizeof buffer, " ETA %d:%02d", static_cast<int>(left) / 60, static_cast<int>(left) % 60);
    eta = buffer;
  }
  if (!tty_) {
    const int tenth = static_cast<int>(std::clamp(fraction, 0.0, 1.0) * 10);
    if (new_stage || (!detail.empty() && tenth != printed_tenth_)) {
      std::fprintf(out_, "[%6.2fs] %.*s %3d%% %.*s%s\n", seconds, static_cast<int>(stage.size()), stage.data(),
                   static_cast<int>(fraction * 100 + 0.5), static_cast<int>(detail.size()), detail.data(), eta.c_str());
      std::fflush(out_);
    }
    printed_tenth_ = tenth;
    stage_ = std::string(stage);
    return;
  }
  stage_ = std::string(stage);
  const int width = 30;
  const int filled = static_cast<int>(std::clamp(fraction, 0.0, 1.0) * width + 0.5);
  std::fprintf(out_, "\r%-18s [%s%s] %3d%% %6.2fs %.*s%s\033[K", stage_.c_str(), std::string(filled, '#').c_str(),
               std::string(width - filled, ' ').c_str(), static_cast<int>(fraction * 100 + 0.5), seconds,
               static_cast<int>(detail.size()), detail.data(), eta.c_str());
  std::fflush(out_);
}

void ProgressBar::finish() {
  if (finished_) return;
  finished_ = true;
  if (tty_ && !stage_.empty()) std::fprintf(out_, "\n");
}

}  // namespace meshattn::tools
