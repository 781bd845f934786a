#!/usr/bin/env bash
# Builds topocast twice, once with the system's glslang (Debian's static
# libraries) and once with glslang built from source (shaderc's fallback,
# forced by SHADERC_LIB_DIR=/nonexistent), then compares what the two compiled:
# the SPIR-V of every shader, and the linear images of the three scenes with
# tc and basic. Not part of the test command (the source build takes 12-30
# minutes on 2 cores); docs/glslang.md gives its last report.
#
#   scripts/glslang-paths.sh [SIZE]     (default 160x120)
set -euo pipefail
cd "$(dirname "$0")/.."
size="${1:-160x120}"
system_dir="${SYSTEM_TARGET_DIR:-/var/cache/topocast-target}"
source_dir="${SOURCE_TARGET_DIR:-/var/cache/topocast-target-glslang-source}"
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT

build() {   # build DIR [ENV...]
    local dir="$1"; shift
    local start=$SECONDS
    env "$@" CARGO_TARGET_DIR="$dir" cargo build --release --quiet 2>&1 | grep -E "glslang:" || true
    echo "  build: $((SECONDS - start)) s (this run; 0-2 s when nothing changed)"
}
out_dir() {   # the OUT_DIR of topocast's newest build script run under DIR
    ls -td "$1"/release/build/topocast-*/out 2>/dev/null | while read -r d; do
        [ -f "$d/shader_manifest.json" ] && { echo "$d"; break; }
    done
}

echo "system glslang ($system_dir):"
build "$system_dir"
echo "glslang from source ($source_dir):"
build "$source_dir" SHADERC_LIB_DIR=/nonexistent

a="$(out_dir "$system_dir")"; b="$(out_dir "$source_dir")"
same=0; differ=0; total=0
for spv in "$a"/*.spv; do
    name="$(basename "$spv")"; total=$((total + 1))
    if cmp -s "$spv" "$b/$name"; then same=$((same + 1)); else differ=$((differ + 1)); fi
done
echo "SPIR-V: $total shaders, $same byte-identical, $differ different"
if command -v spirv-val >/dev/null; then
    bad=0
    for spv in "$a"/*.spv "$b"/*.spv; do
        spirv-val --target-env vulkan1.2 "$spv" >/dev/null 2>&1 || { echo "  spirv-val rejects $spv"; bad=1; }
    done
    [ $bad -eq 0 ] && echo "  spirv-val (vulkan1.2) accepts all $((2 * total)) modules"
fi
if command -v spirv-dis >/dev/null; then
    printf "  %-28s %10s %10s\n" "instructions (differing only)" system source
    for spv in "$a"/*.spv; do
        name="$(basename "$spv")"
        cmp -s "$spv" "$b/$name" && continue
        na=$(spirv-dis --no-header "$spv" | grep -vc '^ *Op\(Name\|MemberName\|Line\|Source\|String\|ModuleProcessed\|NoLine\)\b')
        nb=$(spirv-dis --no-header "$b/$name" | grep -vc '^ *Op\(Name\|MemberName\|Line\|Source\|String\|ModuleProcessed\|NoLine\)\b')
        printf "  %-28s %10s %10s\n" "${name%.spv}" "$na" "$nb"
    done
fi

echo "images ($size, linear premultiplied RGBA):"
for scene in dam fountain tsensor; do
    for method in tc tc-no-lod basic; do
        args=(--method "${method%%-*}")
        [ "$method" = tc-no-lod ] && args+=(--no-lod)
        "$system_dir/release/topocast" render --scene "$scene" "${args[@]}" --size "$size" \
            --out "$work/a.png" --linear "$work/a.npy" >/dev/null
        "$source_dir/release/topocast" render --scene "$scene" "${args[@]}" --size "$size" \
            --out "$work/b.png" --linear "$work/b.npy" >/dev/null
        python3 - "$work/a.npy" "$work/b.npy" "$scene" "$method" <<'PY'
import struct, sys, math
def load(path):
    data = open(path, 'rb').read()
    n = struct.unpack('<H', data[8:10])[0]
    body = data[10 + n:]
    return struct.unpack('<%df' % (len(body) // 4), body)
a, b = load(sys.argv[1]), load(sys.argv[2])
diff = [x - y for x, y in zip(a, b)]
rmse = math.sqrt(sum(d * d for d in diff) / len(diff))
worst = max(abs(d) for d in diff)
print("  %-9s %-10s rmse %.2e  max abs %.2e  %s" % (sys.argv[3], sys.argv[4], rmse, worst,
      "identical" if a == b else "differ"))
PY
        cmp -s "$work/a.png" "$work/b.png" && echo "            PNGs byte-identical" || echo "            PNGs differ"
    done
done
