find_package(GTest REQUIRED)
include(GoogleTest)

# Shared fixture: the committed meshes in tests/data plus analytic surfaces, loaded once.
add_library(meshattn_test_meshes STATIC test_meshes.cpp)
target_link_libraries(meshattn_test_meshes PUBLIC meshattn_geometry GTest::gtest)
target_compile_definitions(meshattn_test_meshes PUBLIC
  MESHATTN_TEST_DATA_DIR="${CMAKE_CURRENT_SOURCE_DIR}/data"
  MESHATTN_EXTERNAL_DATA_DIR="${CMAKE_SOURCE_DIR}/data/test")
meshattn_target_warnings(meshattn_test_meshes)

# Scratch folders, removed when a test process exits (tests/scratch_directory.h).
add_library(meshattn_test_scratch STATIC scratch_directory.cpp)
target_include_directories(meshattn_test_scratch PUBLIC ${CMAKE_SOURCE_DIR})
meshattn_target_warnings(meshattn_test_scratch)

# meshattn_add_test(NAME source LABEL label LIBS ...)
function(meshattn_add_test name source label)
  add_executable(${name} ${source})
  target_link_libraries(${name} PRIVATE meshattn_test_meshes meshattn_test_scratch GTest::gtest_main ${ARGN})
  meshattn_target_warnings(${name})
  gtest_discover_tests(${name} PROPERTIES LABELS ${label} DISCOVERY_TIMEOUT 60)
endfunction()

meshattn_add_test(command_line_test tools/command_line_test.cpp tools meshattn_command_line)
meshattn_add_test(mesh_io_test worker/geometry/mesh_io_test.cpp geometry)
meshattn_add_test(mesh_parsers_test worker/geometry/mesh_parsers_test.cpp geometry)
meshattn_add_test(gltf_parser_test worker/geometry/gltf_parser_test.cpp geometry nlohmann_json::nlohmann_json)
meshattn_add_test(mesh_validation_test worker/geometry/mesh_validation_test.cpp geometry)
meshattn_add_test(laplacian_test worker/geometry/laplacian_test.cpp geometry)
meshattn_add_test(mass_test worker/geometry/mass_test.cpp geometry)
meshattn_add_test(face_gradient_test worker/geometry/face_gradient_test.cpp geometry)
meshattn_add_test(vertex_gradient_test worker/geometry/vertex_gradient_test.cpp geometry)
meshattn_add_test(mollification_test worker/geometry/mollification_test.cpp geometry)
meshattn_add_test(sparse_cholesky_test worker/geometry/sparse_cholesky_test.cpp geometry)
meshattn_add_test(tall_skinny_products_test worker/geometry/tall_skinny_products_test.cpp geometry)
meshattn_add_test(scratch_buffer_test worker/geometry/scratch_buffer_test.cpp geometry)
meshattn_add_test(kernel_path_test worker/geometry/kernel_path_test.cpp geometry)
meshattn_add_test(eigenbasis_test worker/geometry/eigenbasis_test.cpp geometry)
meshattn_add_test(heat_kernel_signature_test worker/geometry/heat_kernel_signature_test.cpp geometry)
meshattn_add_test(poisson_solver_test worker/geometry/poisson_solver_test.cpp geometry)
meshattn_add_test(heat_geodesics_test worker/geometry/heat_geodesics_test.cpp geometry)
meshattn_add_test(operator_set_test worker/geometry/operator_set_test.cpp geometry)
target_sources(operator_set_test PRIVATE ${CMAKE_SOURCE_DIR}/bench/peak_memory.cpp)
meshattn_add_test(real_meshes_test worker/geometry/real_meshes_test.cpp geometry)
meshattn_add_test(operator_cache_test worker/cache/operator_cache_test.cpp geometry meshattn_cache)
meshattn_add_test(upload_map_test worker/cache/upload_map_test.cpp geometry meshattn_cache)

meshattn_add_test(attention_kernel_test worker/nn/attention_kernel_test.cpp nn meshattn_nn)
meshattn_add_test(lanes_test worker/nn/lanes_test.cpp nn meshattn_nn)
meshattn_add_test(complex_linear_test worker/nn/complex_linear_test.cpp nn meshattn_nn)
meshattn_add_test(mass_attention_test worker/nn/mass_attention_test.cpp nn meshattn_nn)
meshattn_add_test(cross_attention_test worker/nn/cross_attention_test.cpp nn meshattn_nn)
meshattn_add_test(mesh_autograd_test worker/nn/mesh_autograd_test.cpp nn meshattn_nn)
meshattn_add_test(gemm_test worker/nn/gemm_test.cpp nn meshattn_nn)
meshattn_add_test(gradient_features_test worker/nn/gradient_features_test.cpp nn meshattn_nn)
meshattn_add_test(diffusion_block_test worker/nn/diffusion_block_test.cpp nn meshattn_nn)
meshattn_add_test(poisson_block_test worker/nn/poisson_block_test.cpp nn meshattn_nn)
meshattn_add_test(model_test worker/nn/model_test.cpp nn meshattn_nn)

# Service: in-process server on loopback ports, C++ client, small models built by the fixture.
add_library(meshattn_service_fixture STATIC service_fixture.cpp)
target_include_directories(meshattn_service_fixture PUBLIC ${CMAKE_SOURCE_DIR})
target_link_libraries(meshattn_service_fixture PUBLIC meshattn_server meshattn_client meshattn_test_scratch
  GTest::gtest)
meshattn_target_warnings(meshattn_service_fixture)

meshattn_add_test(grpc_service_test server/grpc_service_test.cpp service meshattn_service_fixture)
meshattn_add_test(upload_order_test server/upload_order_test.cpp service meshattn_service)
meshattn_add_test(open_inference_service_test server/open_inference_service_test.cpp service meshattn_service_fixture)
meshattn_add_test(mesh_store_test server/mesh_store_test.cpp service meshattn_service_fixture)
meshattn_add_test(inference_service_test server/inference_service_test.cpp service meshattn_service)
meshattn_add_test(upload_session_test server/upload_session_test.cpp service meshattn_service)
meshattn_add_test(metrics_endpoint_test server/metrics_endpoint_test.cpp service meshattn_server)
meshattn_add_test(server_config_test server/server_config_test.cpp service meshattn_server)
meshattn_add_test(job_queue_test worker/pool/job_queue_test.cpp service meshattn_worker)
meshattn_add_test(nearest_neighbors_test worker/tasks/nearest_neighbors_test.cpp service meshattn_worker)
meshattn_add_test(task_runner_test worker/tasks/task_runner_test.cpp service meshattn_worker)

meshattn_add_test(task_codec_test worker/tasks/task_codec_test.cpp service meshattn_worker)

# Cluster: a real PostgreSQL per test process (tests/temporary_postgres.h), blobs in scratch folders.
add_library(meshattn_test_postgres STATIC temporary_postgres.cpp)
target_link_libraries(meshattn_test_postgres PUBLIC meshattn_test_scratch absl::status absl::strings)
meshattn_target_warnings(meshattn_test_postgres)
meshattn_add_test(blob_store_test worker/cluster/blob_store_test.cpp cluster meshattn_cluster)
meshattn_add_test(shared_job_queue_test worker/cluster/shared_job_queue_test.cpp cluster meshattn_cluster
  meshattn_test_postgres)
meshattn_add_test(shared_operator_index_test worker/cluster/shared_operator_index_test.cpp cluster meshattn_cluster
  meshattn_test_postgres)
meshattn_add_test(shared_mesh_store_test server/shared_mesh_store_test.cpp cluster meshattn_service
  meshattn_test_postgres)
meshattn_add_test(shared_job_table_test server/shared_job_table_test.cpp cluster meshattn_service
  meshattn_test_postgres)
# The whole deployment on loopback (PostgreSQL, front ends, worker processes, HAProxy) and its
# faults: tests/cluster/cluster_suite.py.
add_test(NAME cluster_suite_test COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/cluster/run_cluster_suite
  $<TARGET_FILE_DIR:meshattn-server>)
set_tests_properties(cluster_suite_test PROPERTIES LABELS cluster TIMEOUT 900)

add_executable(meshattn-test-models write_test_models_main.cpp)
target_link_libraries(meshattn-test-models PRIVATE meshattn_service_fixture meshattn_command_line)
meshattn_target_warnings(meshattn-test-models)

# Real clients against a real meshattn-server process: Python (Debian's grpcio) and Node (grpc-js).
add_test(NAME python_client_test COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/client/run_client_test python
  $<TARGET_FILE_DIR:meshattn-server>)
add_test(NAME python_package_test COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/client/run_client_test python-package
  $<TARGET_FILE_DIR:meshattn-server>)
add_test(NAME node_package_test COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/client/run_client_test node-package
  $<TARGET_FILE_DIR:meshattn-server>)
add_test(NAME oip_client_test COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/client/run_client_test oip
  $<TARGET_FILE_DIR:meshattn-server>)
add_test(NAME node_client_test COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/client/run_client_test node
  $<TARGET_FILE_DIR:meshattn-server>)
add_test(NAME cli_client_test COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/client/run_client_test cli
  $<TARGET_FILE_DIR:meshattn-server>)
set_tests_properties(python_client_test python_package_test oip_client_test node_client_test node_package_test
  cli_client_test PROPERTIES LABELS service TIMEOUT 300)

# Hostile clients against a real server process (tests/hostile/), and the committed hostile
# inputs (tests/data/hostile/, the fuzzers' findings) replayed through every parser.
add_test(NAME hostile_suite_test COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/hostile/run_hostile_suite
  $<TARGET_FILE_DIR:meshattn-server>)
set_tests_properties(hostile_suite_test PROPERTIES LABELS hostile TIMEOUT 600)
meshattn_add_test(hostile_inputs_test hostile/hostile_inputs_test.cpp hostile meshattn_service)
target_sources(hostile_inputs_test PRIVATE fuzz/upload_session_fuzzer.cpp)
target_compile_definitions(hostile_inputs_test PRIVATE MESHATTN_HOSTILE_DIR="${CMAKE_CURRENT_SOURCE_DIR}/data/hostile")
# A short fuzzing pass of every parser and the upload session (scripts/fuzz: clang, ASan + UBSan);
# a failing input it finds is copied to tests/data/hostile/ and fails the run.
add_test(NAME fuzz_short_test COMMAND ${CMAKE_SOURCE_DIR}/scripts/fuzz --seconds 10)
set_tests_properties(fuzz_short_test PROPERTIES LABELS fuzz TIMEOUT 900)

# The shipped deployment configuration parses, and the Prometheus files pass promtool.
add_test(NAME deploy_server_config_test COMMAND meshattn-server --config ${CMAKE_SOURCE_DIR}/deploy/k8s/server.json
  --check_config)
add_test(NAME deploy_prometheus_config_test COMMAND promtool check config
  ${CMAKE_SOURCE_DIR}/deploy/prometheus/prometheus.yml)
# The distributed overlay: its front-end config parses, its manifests render, HAProxy accepts its
# config (deploy/check-haproxy).
# (the DSN comes from a secret in the pod; any one parses here)
add_test(NAME deploy_distributed_config_test COMMAND meshattn-server
  --config ${CMAKE_SOURCE_DIR}/deploy/distributed/frontend.json --database host=meshattn-postgres --check_config)
add_test(NAME deploy_distributed_render_test COMMAND kubectl kustomize ${CMAKE_SOURCE_DIR}/deploy/distributed)
add_test(NAME deploy_haproxy_config_test COMMAND ${CMAKE_SOURCE_DIR}/deploy/check-haproxy)
set_tests_properties(deploy_server_config_test deploy_prometheus_config_test deploy_distributed_config_test
  deploy_distributed_render_test deploy_haproxy_config_test PROPERTIES LABELS service)

# Data: real skinned characters fetched by scripts/fetch-data (tests/train/test_characters).
add_library(meshattn_test_characters STATIC train/test_characters.cpp)
target_include_directories(meshattn_test_characters PUBLIC ${CMAKE_SOURCE_DIR})
target_link_libraries(meshattn_test_characters PUBLIC meshattn_data)
target_compile_definitions(meshattn_test_characters PRIVATE
  MESHATTN_CHARACTERS_DIR="${CMAKE_SOURCE_DIR}/data/characters")
meshattn_target_warnings(meshattn_test_characters)
meshattn_add_test(skinned_character_test train/skinned_character_test.cpp data meshattn_data)
target_compile_definitions(skinned_character_test PRIVATE MESHATTN_CHARACTERS_DIR="${CMAKE_SOURCE_DIR}/data/characters")
meshattn_add_test(retriangulation_test train/retriangulation_test.cpp data meshattn_data)
meshattn_add_test(surface_projection_test train/surface_projection_test.cpp data meshattn_data)
meshattn_add_test(shape_variation_test train/shape_variation_test.cpp data meshattn_test_characters)
meshattn_add_test(signals_dataset_test train/signals_dataset_test.cpp data meshattn_test_characters)
meshattn_add_test(signal_targets_test train/signal_targets_test.cpp data meshattn_test_characters)
target_compile_definitions(signal_targets_test PRIVATE MESHATTN_DATA_DIR="${CMAKE_SOURCE_DIR}/data")
meshattn_add_test(deform_dataset_test train/deform_dataset_test.cpp data meshattn_test_characters)
meshattn_add_test(hks_dataset_test train/hks_dataset_test.cpp data meshattn_data)
meshattn_add_test(correspondence_dataset_test train/correspondence_dataset_test.cpp data meshattn_test_characters)
meshattn_add_test(evaluation_metrics_test train/evaluation_metrics_test.cpp data meshattn_data)
meshattn_add_test(training_config_test train/training_config_test.cpp data meshattn_training)
target_compile_definitions(training_config_test PRIVATE MESHATTN_SOURCE_DIR="${CMAKE_SOURCE_DIR}")
meshattn_add_test(training_example_test train/training_example_test.cpp data meshattn_training)
target_compile_definitions(training_example_test PRIVATE MESHATTN_DATA_DIR="${CMAKE_SOURCE_DIR}/data")
meshattn_add_test(trainer_test train/trainer_test.cpp data meshattn_training)
target_compile_definitions(trainer_test PRIVATE MESHATTN_DATA_DIR="${CMAKE_SOURCE_DIR}/data")
meshattn_add_test(training_run_test train/training_run_test.cpp data meshattn_training)
target_compile_definitions(training_run_test PRIVATE MESHATTN_DATA_DIR="${CMAKE_SOURCE_DIR}/data")
meshattn_add_test(bundled_models_test train/bundled_models_test.cpp data meshattn_training)
target_compile_definitions(bundled_models_test PRIVATE MESHATTN_DATA_DIR="${CMAKE_SOURCE_DIR}/data"
  MESHATTN_MODELS_DIR="${CMAKE_SOURCE_DIR}/models")
# The training and evaluation tools name what is wrong with their input.
file(WRITE ${CMAKE_CURRENT_BINARY_DIR}/typo-config.json
  "{\"task\": \"signals\", \"name\": \"x\", \"model\": {\"head\": \"linear\"}, "
  "\"data\": {\"character\": \"c.glb\"}, \"training\": {\"stesp\": 3}}")
add_test(NAME train_cli_config_error_test COMMAND meshattn-train --task signals --config
  ${CMAKE_CURRENT_BINARY_DIR}/typo-config.json)
set_tests_properties(train_cli_config_error_test PROPERTIES LABELS data PASS_REGULAR_EXPRESSION "unknown field 'stesp'")
add_test(NAME eval_cli_unknown_model_test COMMAND meshattn-eval signals --model no-such-model --models
  ${CMAKE_SOURCE_DIR}/models)
set_tests_properties(eval_cli_unknown_model_test PROPERTIES LABELS data PASS_REGULAR_EXPRESSION "no-such-model")
# The results' table scripts (docs/), on synthetic records with known values.
add_test(NAME robustness_table_test COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/docs/robustness_table_test.py)
add_test(NAME runtime_table_test COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/docs/runtime_table_test.py)
add_test(NAME hks_folds_table_test COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/docs/hks_folds_table_test.py)
set_tests_properties(robustness_table_test runtime_table_test hks_folds_table_test PROPERTIES LABELS data)

# The tree's formatting rules (scripts/check-format: clang-format for C++ and protobuf, the CMake
# style).
add_test(NAME format_check COMMAND ${CMAKE_SOURCE_DIR}/scripts/check-format)
set_tests_properties(format_check PROPERTIES LABELS style TIMEOUT 300)
