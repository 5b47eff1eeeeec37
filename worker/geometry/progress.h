// Progress reports and cancellation check points for long geometry work.
//
// Long operators (the eigensolver, the whole operator set) take a Progress and call `check` at
// their check points: it reports the stage and fraction done, and throws
// GeometryError(kCancelled) when the caller has cancelled. A default Progress does nothing.
#pragma once

#include <functional>
#include <string_view>

namespace meshattn::geometry {

struct Progress {
  // Called with a stage name ("eigenpairs") and the fraction of that stage done, in [0, 1].
  std::function<void(std::string_view stage, double fraction)> report;
  // Returns true once the work should stop.
  std::function<bool()> is_cancelled;

  // Reports, then throws GeometryError(kCancelled) if cancelled.
  void check(std::string_view stage, double fraction) const;
};

}  // namespace meshattn::geometry
