#include "server/structured_log.h"

#include <chrono>
#include <cstdio>
#include <mutex>

namespace meshattn::server {

void logEvent(LogLevel level, const std::string& event, nlohmann::json fields) {
  static std::mutex mutex;
  const double ts = std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count();
  nlohmann::json line = {{"ts", ts},
                         {"level", level == LogLevel::kInfo      ? "info"
                                   : level == LogLevel::kWarning ? "warning"
                                                                 : "error"},
                         {"event", event}};
  for (auto& [k, v] : fields.items()) line[k] = v;
  const std::string text = line.dump(-1, ' ', false, nlohmann::json::error_handler_t::replace) + "\n";
  std::lock_guard<std::mutex> lock(mutex);
  std::fputs(text.c_str(), stderr);
  std::fflush(stderr);
}

}  // namespace meshattn::server
