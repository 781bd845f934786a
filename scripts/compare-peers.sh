#!/usr/bin/env bash
# Compare topocast with sarracen (the Python SPH visualisation library) on the
# real data sets in ../shared/data: values and samples per second of column
# projections, slices and grids. Writes DIR/report.md and DIR/report.json.
#
#   scripts/compare-peers.sh [--size N] [--grid N] [--out DIR] [--repeats R]
#                            [--sarracen-backend default|cpu|gpu]
#
#   TOPOCAST             the binary (default target/release/topocast; built
#                        with cargo only when that default is missing)
#   TOPOCAST_PEERS_VENV  the Python venv (default
#                        ~/.cache/topocast-peers-venv), created on first use
#
# Defaults are relative to the repository root; a relative --out or TOPOCAST
# given by the caller is relative to the caller's directory.
# The mapping between the two tools' options is documented at the top of
# scripts/compare_peers.py.
set -euo pipefail

caller=$PWD
self="$(cd "$(dirname "$0")" && pwd)/$(basename "$0")"
cd "$(dirname "$self")/.."

# A caller's relative path, made absolute before the cd above matters.
from_caller() {
    case "$1" in
        /*) printf '%s\n' "$1" ;;
        *) printf '%s\n' "$caller/$1" ;;
    esac
}

# Pinned so that the comparison is reproducible; 1.4.1's source is what the
# weight mapping in compare_peers.py was checked against. The rest is left to
# pip. scikit-learn is not a declared dependency, but `import sarracen`
# imports it (sarracen/dust/stokes_number.py).
SARRACEN_VERSION=1.4.1

size=1024
grid=128
out=peers/
passthrough=()
while [ $# -gt 0 ]; do
    case "$1" in
        --size) size=$2; shift 2 ;;
        --grid) grid=$2; shift 2 ;;
        --out) out=$(from_caller "$2"); shift 2 ;;
        --size=*) size=${1#*=}; shift ;;
        --grid=*) grid=${1#*=}; shift ;;
        --out=*) out=$(from_caller "${1#*=}"); shift ;;
        --repeats|--sarracen-backend) passthrough+=("$1" "$2"); shift 2 ;;
        --repeats=*|--sarracen-backend=*) passthrough+=("$1"); shift ;;
        -h|--help) sed -n '2,17p' "$self" | sed 's/^# \{0,1\}//'; exit 0 ;;
        *) echo "compare-peers: unknown argument $1 (see --help)" >&2; exit 2 ;;
    esac
done

venv=${TOPOCAST_PEERS_VENV:-$HOME/.cache/topocast-peers-venv}

# A venv whose pip works; Debian's python3 lacks ensurepip until
# python3-venv is installed, and leaves a half-made venv behind. Only a
# directory that is a venv (pyvenv.cfg) is ever removed.
remove_venv() {
    if [ -e "$venv" ] && [ ! -f "$venv/pyvenv.cfg" ]; then
        echo "compare-peers: $venv exists and is not a venv; set TOPOCAST_PEERS_VENV" >&2
        exit 1
    fi
    rm -rf "$venv"
}
if ! "$venv/bin/python" -m pip --version >/dev/null 2>&1; then
    remove_venv
    if ! python3 -m venv "$venv"; then
        if [ "$(id -u)" -eq 0 ] && command -v apt-get >/dev/null; then
            remove_venv
            apt-get update
            apt-get install -y python3-venv
            python3 -m venv "$venv"
        else
            echo "compare-peers: python3 -m venv failed; install python3-venv" >&2
            exit 1
        fi
    fi
fi

# Install only when the pinned sarracen (or scikit-learn) is missing, so that
# reruns are offline and fast.
if ! "$venv/bin/python" - "$SARRACEN_VERSION" >/dev/null 2>&1 <<'EOF'
import importlib.metadata as md, sys
assert md.version("sarracen") == sys.argv[1]
import sklearn, sarracen  # noqa: F401
EOF
then
    "$venv/bin/python" -m pip install --quiet --upgrade pip
    "$venv/bin/python" -m pip install --quiet "sarracen==$SARRACEN_VERSION" scikit-learn
fi

if [ -n "${TOPOCAST:-}" ]; then
    topocast=$(from_caller "$TOPOCAST")
else
    topocast=target/release/topocast
fi
if [ ! -x "$topocast" ]; then
    if [ -z "${TOPOCAST:-}" ]; then
        cargo build --release
    else
        echo "compare-peers: TOPOCAST=$topocast is not an executable" >&2
        exit 1
    fi
fi

exec "$venv/bin/python" scripts/compare_peers.py --topocast "$topocast" \
    --size "$size" --grid "$grid" --out "$out" ${passthrough[@]+"${passthrough[@]}"}
