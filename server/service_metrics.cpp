#include "server/service_metrics.h"

#include "worker/geometry/scratch_buffer.h"

namespace meshattn::server {

namespace {

// Latency buckets from 0.5 ms to 2 min.
prometheus::Histogram::BucketBoundaries latencyBuckets() {
  return {0.0005, 0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1, 2.5, 5, 10, 30, 60, 120};
}

}  // namespace

ServiceMetrics::ServiceMetrics(prometheus::Registry& r)
    : requests_(prometheus::BuildCounter()
                    .Name("meshattn_requests_total")
                    .Help("RPCs handled, by method and gRPC status code")
                    .Register(r)),
      request_duration_(prometheus::BuildHistogram()
                            .Name("meshattn_request_duration_seconds")
                            .Help("RPC latency from arrival to final status, by method")
                            .Register(r)),
      queue_depth_(
          prometheus::BuildGauge().Name("meshattn_queue_depth").Help("Jobs waiting in the queue").Register(r).Add({})),
      queue_wait_(prometheus::BuildHistogram()
                      .Name("meshattn_queue_wait_seconds")
                      .Help("Time jobs waited in the queue before a worker took them")
                      .Register(r)
                      .Add({}, latencyBuckets())),
      running_jobs_(
          prometheus::BuildGauge().Name("meshattn_running_jobs").Help("Jobs running on workers").Register(r).Add({})),
      jobs_(prometheus::BuildCounter()
                .Name("meshattn_jobs_total")
                .Help("Finished jobs, by kind and final state")
                .Register(r)),
      operator_seconds_(prometheus::BuildHistogram()
                            .Name("meshattn_operator_compute_seconds")
                            .Help("Operator computation time on cache misses, by stage")
                            .Register(r)),
      model_seconds_(prometheus::BuildHistogram()
                         .Name("meshattn_model_inference_seconds")
                         .Help("Network forward time per task, by model")
                         .Register(r)),
      uploaded_bytes_(prometheus::BuildCounter()
                          .Name("meshattn_uploaded_bytes_total")
                          .Help("Mesh bytes received by UploadMesh")
                          .Register(r)
                          .Add({})),
      meshes_stored_(
          prometheus::BuildGauge().Name("meshattn_meshes_stored").Help("Meshes in the mesh store").Register(r).Add({})),
      meshes_quarantined_(prometheus::BuildCounter()
                              .Name("meshattn_mesh_records_quarantined_total")
                              .Help("Stored mesh records that failed to load and were moved to quarantine/")
                              .Register(r)
                              .Add({})),
      uploads_open_(prometheus::BuildGauge()
                        .Name("meshattn_uploads_open")
                        .Help("Uploads in flight, holding a ticket of the upload budget")
                        .Register(r)
                        .Add({})) {}

void ServiceMetrics::recordRequest(const std::string& method, const std::string& code, double seconds) {
  requests_.Add({{"method", method}, {"code", code}}).Increment();
  request_duration_.Add({{"method", method}}, latencyBuckets()).Observe(seconds);
}

void ServiceMetrics::recordJob(const std::string& kind, const std::string& state) {
  jobs_.Add({{"kind", kind}, {"state", state}}).Increment();
}

void ServiceMetrics::recordOutcome(const pool::Job& job, const absl::StatusOr<tasks::TaskResult>& result) {
  recordJob(tasks::taskKindName(job.spec()), pool::toString(job.endState(result.status())));
  if (!result.ok()) return;
  for (const auto& [stage, seconds] : result->operator_stages.seconds) observeOperatorStage(stage, seconds);
  if (!result->model.empty()) observeModel(result->model, result->model_seconds);
}

void ServiceMetrics::observeOperatorStage(const std::string& stage, double seconds) {
  operator_seconds_.Add({{"stage", stage}}, latencyBuckets()).Observe(seconds);
}

void ServiceMetrics::observeModel(const std::string& model, double seconds) {
  model_seconds_.Add({{"model", model}}, latencyBuckets()).Observe(seconds);
}

std::vector<prometheus::MetricFamily> OperatorCacheCollector::Collect() const {
  const cache::OperatorCacheStats& s = cache_.stats();
  auto family = [](const char* name, const char* help, prometheus::MetricType type) {
    prometheus::MetricFamily f;
    f.name = name;
    f.help = help;
    f.type = type;
    return f;
  };
  auto counter = [](double v, std::vector<prometheus::ClientMetric::Label> labels = {}) {
    prometheus::ClientMetric m;
    m.label = std::move(labels);
    m.counter.value = v;
    return m;
  };
  using T = prometheus::MetricType;
  std::vector<prometheus::MetricFamily> out;
  auto hits = family("meshattn_operator_cache_hits_total", "Operator cache hits, by tier", T::Counter);
  hits.metric.push_back(counter(double(s.memory_hits.load()), {{"tier", "memory"}}));
  hits.metric.push_back(counter(double(s.disk_hits.load()), {{"tier", "disk"}}));
  out.push_back(hits);
  auto simple = [&](const char* name, const char* help, double v) {
    auto f = family(name, help, T::Counter);
    f.metric.push_back(counter(v));
    out.push_back(f);
  };
  simple("meshattn_operator_cache_misses_total", "Operator sets that computed at least one tier",
         double(s.misses.load()));
  simple("meshattn_operator_cache_tiers_computed_total", "Operator tiers computed", double(s.tiers_computed.load()));
  simple("meshattn_operator_cache_tiers_reused_total", "Operator tiers a computing request took from the cache instead",
         double(s.tiers_reused.load()));
  simple("meshattn_operator_cache_shared_waits_total", "Requests served by another request's computation",
         double(s.shared_waits.load()));
  simple("meshattn_operator_cache_evictions_total", "Entries evicted from the memory LRU", double(s.evictions.load()));
  simple("meshattn_operator_cache_corrupt_entries_total", "Disk entries that failed verification",
         double(s.corrupt_entries.load()));
  simple("meshattn_operator_cache_disk_written_bytes_total", "Bytes written to the disk store",
         double(s.disk_bytes_written.load()));
  simple("meshattn_operator_cache_disk_read_bytes_total", "Bytes read from the disk store",
         double(s.disk_bytes_read.load()));
  simple("meshattn_operator_cache_disk_evictions_total", "Disk entries removed for the disk budget",
         double(s.disk_evictions.load()));
  auto gauge = [&](const char* name, const char* help, double v) {
    auto f = family(name, help, T::Gauge);
    prometheus::ClientMetric g;
    g.gauge.value = v;
    f.metric.push_back(g);
    out.push_back(f);
  };
  gauge("meshattn_operator_cache_memory_bytes", "Bytes held by the memory LRU", double(s.memory_bytes.load()));
  gauge("meshattn_operator_cache_disk_bytes", "Bytes in the on-disk store", double(s.disk_bytes.load()));
  // The threads' scratch buffers (geometry/scratch_buffer.h): kept between calls (counted against
  // the worker pool's memory budget) and in use by running work.
  gauge("meshattn_scratch_retained_bytes", "Scratch bytes worker threads keep between calls",
        double(geometry::scratchBytesRetained()));
  gauge("meshattn_scratch_in_use_bytes", "Scratch bytes in use by running work", double(geometry::scratchBytesInUse()));
  return out;
}

}  // namespace meshattn::server
