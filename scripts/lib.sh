# Shared set-up for scripts/run and scripts/test: install what a fresh machine lacks.
# Sourced, not run.

repo_root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"

# Runs a command as root (directly, or through sudo when there is one).
as_root() {
  if [ "$(id -u)" = 0 ]; then "$@"; elif command -v sudo >/dev/null; then sudo "$@"; else
    echo "need root to run: $*" >&2; return 1
  fi
}

# Installs the packages of each list named (files under scripts/, one package a line) that
# are missing (apt-get update first).
ensure_system_packages() {
  local wanted=() missing=()
  mapfile -t wanted < <(for list in "$@"; do cat "$repo_root/scripts/$list"; done | grep -v '^\s*#' | grep -v '^\s*$')
  for package in "${wanted[@]}"; do
    dpkg-query -W -f='${Status}' "$package" 2>/dev/null | grep -q 'install ok installed' || missing+=("$package")
  done
  if [ ${#missing[@]} -gt 0 ]; then
    echo "installing system packages: ${missing[*]}"
    as_root apt-get update
    DEBIAN_FRONTEND=noninteractive as_root apt-get install -y --no-install-recommends "${missing[@]}"
  fi
}

# Runs `npm ci` for the web console when its lockfile is newer than node_modules.
ensure_web_dependencies() {
  local web="$repo_root/web"
  [ -f "$web/package.json" ] || return 0
  if ! command -v npm >/dev/null; then
    echo "installing Node.js and npm (for the console's modules)"
    as_root apt-get update
    DEBIAN_FRONTEND=noninteractive as_root apt-get install -y --no-install-recommends nodejs npm
  fi
  if [ ! -f "$web/node_modules/.package-lock.json" ] || [ "$web/package-lock.json" -nt "$web/node_modules/.package-lock.json" ]; then
    echo "installing web dependencies (npm ci)"
    (cd "$web" && npm ci --no-audit --no-fund)
  fi
}

# Installs the Python readers of scripts/python-requirements.txt when they are missing
# (python3 and pip first, from Debian, on a machine without them).
ensure_python_tools() {
  if python3 -c 'import mcap, jsonschema, numpy, pypdf' 2>/dev/null; then return 0; fi
  if ! python3 -m pip --version >/dev/null 2>&1; then
    echo "installing python3 and pip (for the tests' independent readers)"
    as_root apt-get update
    DEBIAN_FRONTEND=noninteractive as_root apt-get install -y --no-install-recommends python3 python3-pip
  fi
  echo "installing the tests' Python readers (pip)"
  python3 -m pip install --quiet -r "$repo_root/scripts/python-requirements.txt" ||
    python3 -m pip install --quiet --break-system-packages -r "$repo_root/scripts/python-requirements.txt"
}

# Installs cargo-deny (the supply-chain check of deny.toml) when it is missing: built from
# crates.io, about 5 minutes on 2 cores, once.
ensure_cargo_deny() {
  if command -v cargo-deny >/dev/null; then return 0; fi
  echo "installing cargo-deny (cargo install --locked)"
  cargo install --locked cargo-deny@0.22.3
}

# Fails when control-core's normal dependencies include an I/O, async, GPU or format crate
# (../shared/style.md, item 1: layering you can see).
# `crate` may not depend, directly or through others, on any crate matching `forbidden`.
forbid_dependencies() {
  local crate=$1 why=$2 forbidden=$3 tree found
  tree=$(cd "$repo_root" && cargo tree -p "$crate" -e normal --prefix none --locked) || {
    echo "layering: cargo tree -p $crate failed" >&2
    return 1
  }
  found=$(printf '%s\n' "$tree" | sed 1d | sort -u | grep -E "^($forbidden) " || true)
  if [ -n "$found" ]; then
    echo "$crate $why; it depends on:" >&2
    echo "$found" >&2
    return 1
  fi
}

# The layers keep out of what the layers above them use (ARCHITECTURE.md, "Code map"). A
# crate may not name one above it at all: cargo refuses the circle.
check_layering() {
  local io='tokio|axum|hyper|wgpu|wgpu-core|mcap|tungstenite|tokio-tungstenite|mio|socket2|toml|serde_json|clap|rusqlite'
  # The site bus (async-nats) is the web side's too: no layer below it may reach it.
  local web='tokio|axum|hyper|tungstenite|tokio-tungstenite|mio|rusqlite|async-nats|hydrotwin-serve'
  forbid_dependencies control-core "must stay pure" "$io"
  forbid_dependencies hydrotwin-session "is the loop: no async, GPU, files, formats or bus" 'tokio|axum|hyper|wgpu|mcap|mio|socket2|toml|rusqlite|async-nats|hydrotwin-(hardware|record|render|sim|serve)'
  forbid_dependencies hydrotwin-hardware "is the link: no async, GPU, files or bus" 'tokio|axum|hyper|wgpu|mcap|mio|rusqlite|async-nats|hydrotwin-(record|render|sim|serve)'
  forbid_dependencies hydrotwin-record "is data: no async, GPU or web" "$web|wgpu|hydrotwin-(hardware|render|sim)"
  forbid_dependencies hydrotwin-scene "is geometry: no async, GPU, files or web" "$web|wgpu|mcap|hydrotwin-.*"
  forbid_dependencies hydrotwin-render "is the view: no async or web" "$web|hydrotwin-(hardware|sim)"
  forbid_dependencies hydrotwin-sim "is offline: no async, GPU or web" "$web|wgpu|hydrotwin-(hardware|render)"
  echo "layering: control-core depends on no I/O, async, GPU or format crate; each server layer on none above it"
}
