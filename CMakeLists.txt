cmake_minimum_required(VERSION 3.20)
project(meshattn VERSION 0.2.0 LANGUAGES C CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()
set(CMAKE_RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bin)
set(CMAKE_LIBRARY_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/lib)
set(CMAKE_ARCHIVE_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/lib)

option(MESHATTN_WERROR "Treat warnings in meshattn's own targets as errors" ON)
option(MESHATTN_BUILD_TESTS "Build the GoogleTest suite" ON)

# --- dependencies (Debian bookworm packages; scripts/install-deps installs them) ---------------
find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(OpenMesh REQUIRED)
find_package(OpenMP REQUIRED)
find_package(absl CONFIG REQUIRED)
find_package(OpenSSL REQUIRED)
find_package(Threads REQUIRED)
find_package(BLAS REQUIRED)
find_package(LAPACK REQUIRED)
find_package(Torch REQUIRED)
find_package(dnnl CONFIG REQUIRED)  # oneDNN, which LibTorch links: its sgemm for the networks' products
find_package(nlohmann_json 3 REQUIRED)
find_package(Protobuf REQUIRED)
find_package(gRPC CONFIG REQUIRED)
find_package(prometheus-cpp CONFIG REQUIRED)
find_package(TinyGLTF CONFIG REQUIRED)  # glTF / GLB uploads (libtinygltf-dev)
find_path(CHOLMOD_INCLUDE_DIR cholmod.h PATH_SUFFIXES suitesparse REQUIRED)
find_library(CHOLMOD_LIBRARY cholmod REQUIRED)

# Warnings for our own targets only; third-party headers come in as SYSTEM includes.
function(meshattn_target_warnings target)
  target_compile_options(${target} PRIVATE -Wall -Wextra -Wpedantic -Wno-sign-compare)
  if(MESHATTN_WERROR)
    target_compile_options(${target} PRIVATE -Werror)
  endif()
endfunction()

# --- storage: atomic files ------------------------------------------------------------------
add_library(meshattn_storage worker/storage/atomic_file.cpp)
target_include_directories(meshattn_storage PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(meshattn_storage PUBLIC absl::status absl::strings)
meshattn_target_warnings(meshattn_storage)

# --- geometry: mesh I/O, validation, intrinsic operators ------------------------------------
add_library(meshattn_geometry
  worker/geometry/surface_mesh.cpp
  worker/geometry/geometry_error.cpp
  worker/geometry/mesh_io.cpp
  worker/geometry/mesh_parsers.cpp
  worker/geometry/gltf_parser.cpp
  worker/geometry/mesh_validation.cpp
  worker/geometry/connected_components.cpp
  worker/geometry/sparse_matrix.cpp
  worker/geometry/progress.cpp
  worker/geometry/dense_eigen.cpp
  worker/geometry/edge_lengths.cpp
  worker/geometry/mollification.cpp
  worker/geometry/laplacian.cpp
  worker/geometry/mass.cpp
  worker/geometry/face_gradient.cpp
  worker/geometry/vertex_normals.cpp
  worker/geometry/tangent_frames.cpp
  worker/geometry/vertex_gradient.cpp
  worker/geometry/sparse_cholesky.cpp
  worker/geometry/supernodal_solve.cpp
  worker/geometry/tall_skinny_products.cpp
  worker/geometry/scratch_buffer.cpp
  worker/geometry/kernel_path.cpp
  worker/geometry/eigenbasis.cpp
  worker/geometry/heat_kernel_signature.cpp
  worker/geometry/poisson_solver.cpp
  worker/geometry/heat_geodesics.cpp
  worker/geometry/operator_set.cpp
  worker/geometry/icosphere.cpp
)
target_include_directories(meshattn_geometry PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_include_directories(meshattn_geometry SYSTEM PUBLIC ${CHOLMOD_INCLUDE_DIR})
target_compile_definitions(meshattn_geometry PUBLIC EIGEN_USE_BLAS _USE_MATH_DEFINES)
target_link_libraries(meshattn_geometry
  PUBLIC meshattn_storage Eigen3::Eigen absl::status absl::statusor absl::strings absl::flat_hash_map OpenMP::OpenMP_CXX
  PRIVATE OpenMeshCore TinyGLTF::TinyGLTF ${CHOLMOD_LIBRARY} ${LAPACK_LIBRARIES} ${BLAS_LIBRARIES})
meshattn_target_warnings(meshattn_geometry)

# --- runtime: process-wide thread budget and allocator setup -------------------------------
add_library(meshattn_runtime worker/runtime/process_setup.cpp worker/runtime/memory_limit.cpp
  worker/runtime/status_details.cpp)
target_include_directories(meshattn_runtime PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(meshattn_runtime PUBLIC OpenMP::OpenMP_CXX absl::status absl::strings)
meshattn_target_warnings(meshattn_runtime)

# --- operator cache: content hash, memory LRU over an on-disk store --------------------------
add_library(meshattn_cache
  worker/cache/content_hash.cpp
  worker/cache/checksummed_file.cpp
  worker/cache/stored_mesh.cpp
  worker/cache/upload_map.cpp
  worker/cache/operator_serialization.cpp
  worker/cache/operator_cache.cpp
)
target_link_libraries(meshattn_cache PUBLIC meshattn_geometry Threads::Threads PRIVATE OpenSSL::Crypto)
meshattn_target_warnings(meshattn_cache)

# --- nn: attention kernels and layers, backbones, heads (LibTorch, CPU) -----------------------
add_library(meshattn_nn
  worker/nn/attention_kernel.cpp
  worker/nn/fused_attention.cpp
  worker/nn/register_tile_attention.cpp
  worker/nn/mass_attention.cpp
  worker/nn/cross_attention.cpp
  worker/nn/mesh_tensors.cpp
  worker/nn/mesh_autograd.cpp
  worker/nn/complex_linear.cpp
  worker/nn/poisson_block.cpp
  worker/nn/diffusion_block.cpp
  worker/nn/gradient_features.cpp
  worker/nn/gemm.cpp
  worker/nn/njf_head.cpp
  worker/nn/model.cpp
  worker/nn/model_package.cpp
)
target_include_directories(meshattn_nn PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_include_directories(meshattn_nn SYSTEM PUBLIC ${TORCH_INCLUDE_DIRS})
target_link_libraries(meshattn_nn PUBLIC meshattn_geometry meshattn_cache ${TORCH_LIBRARIES}
  nlohmann_json::nlohmann_json
  PRIVATE DNNL::dnnl)
meshattn_target_warnings(meshattn_nn)

# --- proto: the gRPC API (proto/meshattn/v1) and the standard error details ------------------
add_subdirectory(proto)

# --- worker: tasks (HKS, models, correspondence), job queue and worker pool --------------------
add_library(meshattn_worker
  worker/tasks/task.cpp
  worker/tasks/model_registry.cpp
  worker/tasks/model_inputs.cpp
  worker/tasks/nearest_neighbors.cpp
  worker/tasks/task_runner.cpp
  worker/tasks/task_codec.cpp
  worker/pool/job.cpp
  worker/pool/job_queue.cpp
  worker/pool/worker_pool.cpp
)
target_link_libraries(meshattn_worker PUBLIC meshattn_nn meshattn_cache meshattn_runtime Threads::Threads)
meshattn_target_warnings(meshattn_worker)

# --- cluster: shared state on PostgreSQL (libpqxx) and blobs on a shared volume -----------------
find_package(PkgConfig REQUIRED)
pkg_check_modules(PQXX REQUIRED IMPORTED_TARGET libpqxx)
add_library(meshattn_cluster
  worker/cluster/advisory_lock.cpp
  worker/cluster/blob_store.cpp
  worker/cluster/cluster_runner.cpp
  worker/cluster/notification_listener.cpp
  worker/cluster/postgres_pool.cpp
  worker/cluster/schema_migrations.cpp
  worker/cluster/shared_job_queue.cpp
  worker/cluster/shared_mesh_index.cpp
  worker/cluster/shared_operator_index.cpp
)
target_link_libraries(meshattn_cluster PUBLIC meshattn_worker PkgConfig::PQXX absl::status absl::strings)
meshattn_target_warnings(meshattn_cluster)

# --- train: skinned characters (GLB, IQM), LBS posing, the datasets ----------------------------
add_library(meshattn_data
  train/skinned_character.cpp
  train/skinning_weights.cpp
  train/gltf_loader.cpp
  train/iqm_loader.cpp
  train/retriangulation.cpp
  train/isotropic_remesh.cpp
  train/surface_projection.cpp
  train/shape_variation.cpp
  train/instance_sampling.cpp
  train/signal_targets.cpp
  train/signals_dataset.cpp
  train/deform_dataset.cpp
  train/hks_dataset.cpp
  train/correspondence_dataset.cpp
  train/evaluation_metrics.cpp
)
target_link_libraries(meshattn_data PUBLIC meshattn_geometry meshattn_cache nlohmann_json::nlohmann_json absl::strings
  PRIVATE OpenMeshCore OpenMeshTools)
# GCC 12 reports a false maybe-uninitialized inside libstdc++ for OpenMesh's property vectors
# (OpenMesh::VectorT in the decimater and the re-mesher); the warning stays on everywhere else.
set_source_files_properties(train/retriangulation.cpp train/isotropic_remesh.cpp
  PROPERTIES COMPILE_OPTIONS -Wno-maybe-uninitialized)
meshattn_target_warnings(meshattn_data)

# --- server: the service without gRPC (store, uploads, admission, metrics) and its gRPC layer --
add_library(meshattn_service
  server/mesh_store.cpp
  server/upload_session.cpp
  server/upload_budget.cpp
  server/service_metrics.cpp
  server/inference_service.cpp
  server/upload_order.cpp
  server/shared_job_table.cpp
)
target_link_libraries(meshattn_service PUBLIC meshattn_worker meshattn_cluster prometheus-cpp::core absl::strings
  PRIVATE OpenSSL::Crypto)
meshattn_target_warnings(meshattn_service)

add_library(meshattn_server
  server/status_mapping.cpp
  server/bearer_auth.cpp
  server/proto_conversion.cpp
  server/idle_streams.cpp
  server/grpc_service.cpp
  server/open_inference_service.cpp
  server/server_config.cpp
  server/structured_log.cpp
  server/metrics_endpoint.cpp
  server/meshattn_server.cpp
)
target_link_libraries(meshattn_server
  PUBLIC meshattn_service meshattn_proto gRPC::grpc++ gRPC::grpc++_reflection prometheus-cpp::core
  PRIVATE OpenSSL::Crypto meshattn_command_line meshattn_runtime)
target_compile_definitions(meshattn_server PRIVATE MESHATTN_VERSION="${PROJECT_VERSION}")
meshattn_target_warnings(meshattn_server)

# --- training: examples, losses, the trainer and evaluation (LibTorch) ------------------------
add_library(meshattn_training
  train/training_config.cpp
  train/training_example.cpp
  train/training_loss.cpp
  train/trainer.cpp
  train/model_evaluation.cpp
  train/results_table.cpp
  train/training_record.cpp
  train/training_run.cpp
  train/evaluation_protocols.cpp
)
target_link_libraries(meshattn_training PUBLIC meshattn_data meshattn_worker)
meshattn_target_warnings(meshattn_training)

add_executable(meshattn-train tools/meshattn_train_main.cpp)
target_link_libraries(meshattn-train PRIVATE meshattn_training meshattn_runtime meshattn_progress_bar
  meshattn_command_line)
meshattn_target_warnings(meshattn-train)

add_executable(meshattn-eval tools/meshattn_eval_main.cpp)
target_link_libraries(meshattn-eval PRIVATE meshattn_training meshattn_runtime meshattn_progress_bar
  meshattn_command_line)
meshattn_target_warnings(meshattn-eval)

add_executable(meshattn-model tools/meshattn_model_main.cpp)
target_link_libraries(meshattn-model PRIVATE meshattn_worker meshattn_command_line)
meshattn_target_warnings(meshattn-model)

# --- client: the C++ client library (proto + gRPC only) and the meshattn CLI -----------------
add_library(meshattn_client client/meshattn_client.cpp)
target_include_directories(meshattn_client PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(meshattn_client PUBLIC meshattn_proto absl::statusor absl::strings)
meshattn_target_warnings(meshattn_client)

add_library(meshattn_progress_bar tools/progress_bar.cpp)
target_include_directories(meshattn_progress_bar PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
meshattn_target_warnings(meshattn_progress_bar)

# The argument parser of every executable (tools/command_line.h).
add_library(meshattn_command_line tools/command_line.cpp)
target_include_directories(meshattn_command_line PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(meshattn_command_line PUBLIC absl::status absl::strings)
meshattn_target_warnings(meshattn_command_line)

add_executable(meshattn client/cli/meshattn_main.cpp client/cli/colormap.cpp)
target_link_libraries(meshattn PRIVATE meshattn_client meshattn_geometry meshattn_progress_bar
  meshattn_command_line nlohmann_json::nlohmann_json)
meshattn_target_warnings(meshattn)

add_executable(meshattn-load bench/meshattn_load_main.cpp)
target_link_libraries(meshattn-load PRIVATE meshattn_client meshattn_command_line nlohmann_json::nlohmann_json)
meshattn_target_warnings(meshattn-load)

add_executable(meshattn-server server/main.cpp)
target_link_libraries(meshattn-server PRIVATE meshattn_server meshattn_runtime)
meshattn_target_warnings(meshattn-server)

add_executable(meshattn-worker worker/meshattn_worker_main.cpp worker/cluster/worker_process.cpp)
target_link_libraries(meshattn-worker PRIVATE meshattn_cluster meshattn_server meshattn_runtime meshattn_command_line)
meshattn_target_warnings(meshattn-worker)

# --- executables -------------------------------------------------------------------------
add_executable(meshattn-bench bench/meshattn_bench_main.cpp bench/operators_benchmark.cpp
  bench/attention_benchmark.cpp bench/models_benchmark.cpp bench/peak_memory.cpp bench/mesh_spec.cpp
  bench/diffusionnet_reference.cpp bench/kernels_benchmark.cpp)
target_link_libraries(meshattn-bench PRIVATE meshattn_worker meshattn_cache meshattn_runtime meshattn_nn
  meshattn_command_line)
meshattn_target_warnings(meshattn-bench)

add_executable(meshattn-operators tools/meshattn_operators_main.cpp)
target_link_libraries(meshattn-operators PRIVATE meshattn_cache meshattn_runtime meshattn_progress_bar
  meshattn_command_line)
meshattn_target_warnings(meshattn-operators)

# --- tests -------------------------------------------------------------------------------
if(MESHATTN_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
