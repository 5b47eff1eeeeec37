// Structured logs: one JSON object per line on stderr ({"ts":..., "level":..., "event":..., ...}).
#pragma once

#include <nlohmann/json.hpp>
#include <string>

namespace meshattn::server {

enum class LogLevel { kInfo, kWarning, kError };

// Thread safe; lines are never interleaved.
void logEvent(LogLevel level, const std::string& event, nlohmann::json fields = nlohmann::json::object());

}  // namespace meshattn::server
