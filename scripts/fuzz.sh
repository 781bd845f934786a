#!/usr/bin/env bash
# Fuzzes every file loader and the points CSV with cargo-fuzz (libFuzzer), a
# bounded time per target, and writes what it found to docs/fuzz/report.md.
# Not part of CI. Needs network the first time (nightly toolchain,
# cargo-fuzz, the fuzz crate's dependencies).
#
#   scripts/fuzz.sh [SECONDS_PER_TARGET] [TARGET ...]     (default 600, all)
#
# Targets: csv points binary vtk bgeo phantom (fuzz/fuzz_targets/). Seeds:
# fuzz/seeds.py's small valid files plus the real files under tests/data and
# ../shared/data when present. A crash leaves its input in
# fuzz/artifacts/TARGET/; turn each into a regression test (tests/fuzz_regressions.rs).
set -euo pipefail
cd "$(dirname "$0")/.."
seconds="${1:-600}"
shift || true
targets=("$@")
[ ${#targets[@]} -gt 0 ] || targets=(csv points binary vtk bgeo phantom)

rustup toolchain list | grep -q '^nightly' || rustup toolchain install nightly --profile minimal
command -v cargo-fuzz >/dev/null 2>&1 || cargo install cargo-fuzz --locked
export CARGO_TARGET_DIR="${FUZZ_TARGET_DIR:-/var/cache/topocast-fuzz-target}"

seeds=fuzz/corpus-seeds
rm -rf "$seeds"
python3 fuzz/seeds.py "$seeds"
shared=../shared/data
add_seed() { [ -f "$2" ] && cp "$2" "$seeds/$1/" || true; }
add_seed vtk tests/data/splishsplash-dam-fresh/ParticleData_Fluid_2.vtk
add_seed bgeo tests/data/splishsplash-dam-fresh/ParticleData_Fluid_2.bgeo
add_seed vtk "$shared/splishsplash-dam/ParticleData_Fluid_5.vtk"
add_seed bgeo "$shared/splishsplash-dam/ParticleData_Fluid_5.bgeo"
add_seed phantom "$shared/phantom-sedov/sedov_00004"

fuzz() { (cd fuzz && cargo +nightly fuzz "$@"); }
fuzz build --release --debug-assertions --sanitizer none
mkdir -p fuzz/logs docs/fuzz
report=docs/fuzz/report.md
{
    echo "# Fuzzing the loaders"
    echo
    echo "\`scripts/fuzz.sh $seconds\` at $(git rev-parse --short=12 HEAD) on $(date -u +%Y-%m-%d), $(nproc) cores, one job per target, libFuzzer via cargo-fuzz, release build with debug assertions (integer overflow panics), no sanitizer (safe Rust), -rss_limit_mb=2048."
    echo
    echo "| target | seconds | executions | exec/s | corpus | crashes / timeouts / OOM |"
    echo "|---|---:|---:|---:|---:|---|"
} > "$report"
for t in "${targets[@]}"; do
    mkdir -p "fuzz/corpus/$t" "fuzz/artifacts/$t"
    log="fuzz/logs/$t.log"
    set +e
    fuzz run --release --debug-assertions --sanitizer none "$t" "corpus/$t" "../$seeds/$t" -- \
        -max_total_time="$seconds" -rss_limit_mb=2048 -timeout=10 -max_len=65536 \
        -print_final_stats=1 -artifact_prefix="artifacts/$t/" > "$log" 2>&1
    rc=$?
    set -e
    execs=$(grep -o 'stat::number_of_executed_units: *[0-9]*' "$log" | tail -1 | grep -o '[0-9]*$' || echo "?")
    rate=$(grep -o 'stat::average_exec_per_sec: *[0-9]*' "$log" | tail -1 | grep -o '[0-9]*$' || echo "?")
    corpus=$(ls "fuzz/corpus/$t" | wc -l)
    found=$(ls "fuzz/artifacts/$t" 2>/dev/null | tr '\n' ' ')
    echo "| $t | $seconds | $execs | $rate | $corpus | ${found:-none} (exit $rc) |" >> "$report"
    echo "fuzz: $t: $execs executions, artifacts: ${found:-none}"
done
cat "$report"
