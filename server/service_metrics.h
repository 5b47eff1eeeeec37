// ServiceMetrics: the service's Prometheus metrics, as typed handles created once from a registry.
//
// Names follow Prometheus conventions (prefix meshattn_, base units, _total on counters,
// histograms for latencies so replicas aggregate):
//   meshattn_requests_total{method,code}            counter
//   meshattn_request_duration_seconds{method}        histogram
//   meshattn_queue_depth                             gauge
//   meshattn_queue_wait_seconds                      histogram
//   meshattn_running_jobs                            gauge
//   meshattn_jobs_total{kind,state}                  counter (finished jobs)
//   meshattn_operator_compute_seconds{stage}         histogram (cache misses)
//   meshattn_model_inference_seconds{model}          histogram
//   meshattn_uploaded_bytes_total                    counter
//   meshattn_meshes_stored                           gauge
// and, read from the operator cache at scrape time (OperatorCacheCollector):
//   meshattn_operator_cache_hits_total{tier}, _misses_total, _shared_waits_total, _evictions_total,
//   _corrupt_entries_total, _memory_bytes, _disk_written_bytes_total, _disk_read_bytes_total.
#pragma once

#include <prometheus/collectable.h>
#include <prometheus/counter.h>
#include <prometheus/family.h>
#include <prometheus/gauge.h>
#include <prometheus/histogram.h>
#include <prometheus/registry.h>

#include <string>

#include "absl/status/statusor.h"
#include "worker/cache/operator_cache.h"
#include "worker/pool/job.h"

namespace meshattn::server {

class ServiceMetrics {
 public:
  explicit ServiceMetrics(prometheus::Registry& registry);

  // method: the RPC's short name ("Describe"); code: the gRPC code name ("OK", "NOT_FOUND").
  void recordRequest(const std::string& method, const std::string& code, double seconds);
  void setQueueDepth(int64_t depth) { queue_depth_.Set(double(depth)); }
  void observeQueueWait(double seconds) { queue_wait_.Observe(seconds); }
  void setRunningJobs(int64_t running) { running_jobs_.Set(double(running)); }
  void recordJob(const std::string& kind, const std::string& state);
  // A finished job: its kind and end state, and a result's operator stages and model time.
  void recordOutcome(const pool::Job& job, const absl::StatusOr<tasks::TaskResult>& result);
  void observeOperatorStage(const std::string& stage, double seconds);
  void observeModel(const std::string& model, double seconds);
  void addUploadedBytes(int64_t bytes) { uploaded_bytes_.Increment(double(bytes)); }
  void setMeshesStored(int64_t count) { meshes_stored_.Set(double(count)); }
  void addMeshRecordsQuarantined(int64_t count) { meshes_quarantined_.Increment(double(count)); }
  void setUploadsOpen(int64_t count) { uploads_open_.Set(double(count)); }

 private:
  prometheus::Family<prometheus::Counter>& requests_;
  prometheus::Family<prometheus::Histogram>& request_duration_;
  prometheus::Gauge& queue_depth_;
  prometheus::Histogram& queue_wait_;
  prometheus::Gauge& running_jobs_;
  prometheus::Family<prometheus::Counter>& jobs_;
  prometheus::Family<prometheus::Histogram>& operator_seconds_;
  prometheus::Family<prometheus::Histogram>& model_seconds_;
  prometheus::Counter& uploaded_bytes_;
  prometheus::Gauge& meshes_stored_;
  prometheus::Counter& meshes_quarantined_;
  prometheus::Gauge& uploads_open_;
};

// Exposes OperatorCacheStats and the scratch buffers' byte counts at scrape time (both are plain
// atomics, no Prometheus types).
class OperatorCacheCollector : public prometheus::Collectable {
 public:
  explicit OperatorCacheCollector(const cache::OperatorCache& cache) : cache_(cache) {}
  std::vector<prometheus::MetricFamily> Collect() const override;

 private:
  const cache::OperatorCache& cache_;
};

}  // namespace meshattn::server
