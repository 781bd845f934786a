#!/usr/bin/env bash
# The full benchmark (Table 1 at 800x600 from the scenes' cameras and from 4x
# their distance, the LOD-bias/step sweep, scaling, the slab sweep) and the
# occupancy report, on a machine with a GPU, in under 8 minutes. Writes the
# same files as `topocast bench` (results.json, table.md, speed-vs-accuracy.png,
# scaling.png) plus occupancy.json and info.json into OUT_DIR (default gpu-bench-out).
#
# Usage: scripts/gpu-bench.sh [OUT_DIR]
#   TOPOCAST_BIN   a prebuilt topocast binary (default: target/release/topocast,
#                  else `cargo build --release`, which builds glslang: minutes)
#   BENCH_ARGS     replaces the bench arguments below
#   BENCH_TIMEOUT  seconds the bench may take (default 420)
#
# Vulkan loader: where libvulkan.so.1 is missing, the script unpacks .deb files
# from .gl/ (apt-get download libvulkan1 on a machine with network), or installs
# libvulkan1 with apt-get as root. NVIDIA containers that keep the ICD under
# /usr/local/nvidia get VK_DRIVER_FILES pointed at it.
set -euo pipefail
cd "$(dirname "$0")/.."
out="${1:-gpu-bench-out}"
mkdir -p "$out"
start=$(date +%s)

if ! ldconfig -p 2>/dev/null | grep -q 'libvulkan\.so\.1'; then
    if compgen -G ".gl/*.deb" >/dev/null; then
        echo "gpu-bench: no Vulkan loader; unpacking .gl/*.deb"
        for f in .gl/*.deb; do dpkg -x "$f" /; done
        ldconfig
    elif command -v apt-get >/dev/null && [ "$(id -u)" -eq 0 ]; then
        echo "gpu-bench: no Vulkan loader; installing libvulkan1"
        apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq libvulkan1 >/dev/null
    else
        echo "gpu-bench: no Vulkan loader (libvulkan.so.1). Install libvulkan1, or put its .deb in .gl/" >&2
        exit 1
    fi
fi
nvidia_icd=/usr/local/nvidia/share/vulkan/icd.d/nvidia_icd.json
if [ -z "${VK_DRIVER_FILES:-}" ] && [ -f "$nvidia_icd" ] \
    && ! ls /usr/share/vulkan/icd.d/nvidia* /etc/vulkan/icd.d/nvidia* >/dev/null 2>&1; then
    export VK_DRIVER_FILES="$nvidia_icd"
fi

bin="${TOPOCAST_BIN:-}"
if [ -z "$bin" ]; then
    target="${CARGO_TARGET_DIR:-target}"
    if [ ! -x "$target/release/topocast" ]; then
        echo "gpu-bench: building topocast (release)"
        cargo build --release
    fi
    bin="$target/release/topocast"
fi

"$bin" info --json | tee "$out/info.json"
"$bin" occupancy --json >"$out/occupancy.json"
"$bin" occupancy
# shellcheck disable=SC2206
args=(${BENCH_ARGS:---size 800x600 --runs 5 --warmup 2 --camera-distances 1,4})
timeout "${BENCH_TIMEOUT:-420}" "$bin" bench "${args[@]}" --out-dir "$out"
echo "gpu-bench: done in $(( $(date +%s) - start )) s; files in $out"
