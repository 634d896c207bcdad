# Sourced by the setup scripts: `step TITLE COMMAND...` prints a header, runs
# COMMAND with its output appended to $SETUP_LOG (apt, pip and the compiler
# are long-winded), and prints the step's elapsed time; on failure it shows
# the log's last 60 lines and exits.
SETUP_LOG=${SETUP_LOG:-$PWD/setup.log}
step() {
  local title=$1 t=$SECONDS
  shift
  printf '==> %s ... ' "$title"
  echo "==> $title ($(date -u +%H:%M:%S))" >>"$SETUP_LOG"
  if "$@" >>"$SETUP_LOG" 2>&1; then
    echo "$((SECONDS - t)) s"
  else
    local rc=$?
    echo "FAILED (status $rc, after $((SECONDS - t)) s); the log's end:"
    tail -n 60 "$SETUP_LOG" | sed 's/^/    /'
    echo "the whole log: $SETUP_LOG"
    exit "$rc"
  fi
}
