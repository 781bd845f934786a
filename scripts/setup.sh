#!/usr/bin/env bash
# Installs what topocast needs on Debian/Ubuntu: the Vulkan loader, lavapipe
# (Mesa's CPU Vulkan driver, for machines without a GPU), the validation
# layer, the system's shaderc, glslang and SPIRV-Tools static libraries (which
# build.rs links, so glslang is not compiled: see crates/shaderc-link), g++
# (the linker driver, and the compiler should glslang ever be built from
# source), a TrueType font for the labels of bench's charts, and Xvfb (a
# virtual X display, for the window of `topocast view` in the tests).
# With --mpi also Open MPI (mpirun, and the headers and mpicc the `mpi`
# feature's bindings build against) and libclang (their bindgen): then the
# test command builds and runs the `mpirun` tests (tests/mpi.rs).
# As root it runs apt-get; otherwise it prints the exact command to run.
set -euo pipefail

packages=(libvulkan1 mesa-vulkan-drivers vulkan-validationlayers g++ fonts-dejavu-core xvfb xauth)
with_mpi=0
for arg in "$@"; do
    case "$arg" in
        --mpi) with_mpi=1 ;;
        *) echo "setup: unknown option $arg (known: --mpi)" >&2; exit 2 ;;
    esac
done
if [ "$with_mpi" -eq 1 ]; then
    packages+=(openmpi-bin libopenmpi-dev libclang-dev clang)
fi
# glslang: the system's static libraries where the distribution has them
# (Debian 12, Ubuntu 22.04 and later), else what building it from source needs.
glslang_packages=(libshaderc-dev glslang-dev spirv-tools)
known() { apt-cache show "${glslang_packages[@]}" >/dev/null 2>&1; }
if command -v apt-cache >/dev/null 2>&1 && ! known && [ "$(id -u)" -eq 0 ]; then
    apt-get update -qq   # a machine whose package lists were never fetched
fi
if command -v apt-cache >/dev/null 2>&1 && known; then
    packages+=("${glslang_packages[@]}")
else
    packages+=(cmake python3 git)
fi
missing=()
for p in "${packages[@]}"; do
    dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done

if [ ${#missing[@]} -gt 0 ]; then
    if ! command -v apt-get >/dev/null 2>&1; then
        echo "setup: please install the Vulkan loader, a Vulkan driver (or lavapipe), the Khronos validation layer and g++; shaderc with glslang and SPIRV-Tools if your system packages them (otherwise cmake, git and python3, and the build compiles glslang): ${missing[*]}" >&2
        exit 1
    fi
    if [ "$(id -u)" -ne 0 ]; then
        echo "setup: missing packages; run this, then try again:" >&2
        echo "  sudo apt-get update && sudo apt-get install -y ${missing[*]}" >&2
        exit 1
    fi
    echo "setup: installing ${missing[*]}"
    apt-get update -qq
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${missing[@]}" >/dev/null
fi

if ! command -v cargo >/dev/null 2>&1; then
    echo "setup: cargo not found; install Rust from https://rustup.rs" >&2
    exit 1
fi
echo "setup: ok (Vulkan loader, driver, validation layer, shaderc/glslang/SPIRV-Tools, g++, DejaVu font, Xvfb$([ "$with_mpi" -eq 1 ] && echo ", Open MPI, libclang"))"
