# Sourced by the tests that drive a real meshattn-server process (tests/client/run_client_test,
# tests/hostile/run_hostile_suite): start_test_server WORK BIN_DIR [SERVER_ARGS...] writes small
# test models to WORK/models, starts the server on loopback with its data in WORK/data (kept
# across restarts), waits until it serves, and sets server_pid, server (127.0.0.1:PORT) and
# metrics_port. stop_test_server sends SIGTERM and waits for the drain.
start_test_server() {
  local work="$1" bin="$2"
  shift 2
  [[ -d "$work/models" ]] || "$bin/meshattn-test-models" "$work/models" >/dev/null
  : >"$work/server.log"
  "$bin/meshattn-server" --listen 127.0.0.1:0 --metrics_listen 127.0.0.1:0 --models "$work/models" \
    --data_directory "$work/data" --grace_seconds 5 "$@" 2>"$work/server.log" &
  server_pid=$!
  local port=""
  for _ in $(seq 1 400); do
    if grep -q '"event":"serving"' "$work/server.log" 2>/dev/null; then
      port="$(grep '"event":"listening"' "$work/server.log" | sed 's/.*"port":\([0-9]*\).*/\1/')"
      metrics_port="$(grep '"event":"listening"' "$work/server.log" | sed 's/.*"metrics_port":\([0-9]*\).*/\1/')"
      break
    fi
    kill -0 "$server_pid" 2>/dev/null || { cat "$work/server.log"; return 1; }
    sleep 0.05
  done
  [[ -n "$port" ]] || { echo "server did not start"; cat "$work/server.log"; return 1; }
  server="127.0.0.1:$port"
}

stop_test_server() {
  [[ -n "${server_pid:-}" ]] || return 0
  kill -TERM "$server_pid" 2>/dev/null || true
  local status=0
  wait "$server_pid" || status=$?
  server_pid=""
  return $status
}
