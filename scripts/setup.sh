#!/usr/bin/env bash
# Installs what topocast needs on Debian/Ubuntu: the Vulkan loader, lavapipe
# (Mesa's CPU Vulkan driver, for machines without a GPU), the validation
# layer, cmake/g++/python3 to build glslang (shaderc's build-from-source), and
# a TrueType font for the labels of bench's charts, and Xvfb (a virtual X
# display, for the window of `topocast view` in the tests).
# As root it runs apt-get; otherwise it prints the exact command to run.
set -euo pipefail

packages=(libvulkan1 mesa-vulkan-drivers vulkan-validationlayers cmake g++ python3 fonts-dejavu-core xvfb xauth)
missing=()
for p in "${packages[@]}"; do
    dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done

if [ ${#missing[@]} -gt 0 ]; then
    if ! command -v apt-get >/dev/null 2>&1; then
        echo "setup: please install the Vulkan loader, a Vulkan driver (or lavapipe), the Khronos validation layer, cmake, g++ and python3: ${missing[*]}" >&2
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
echo "setup: ok (Vulkan loader, driver, validation layer, cmake, g++, python3, DejaVu font, Xvfb)"
