#!/usr/bin/env bash
# Every shipped scenario run twice by `tether simulate`: with the integrator its file selects
# and with `--integrator auto` (its implicit partner the file's implicit method where the file
# selects one, ESDIRK547 otherwise), at the file's tolerance and end time unless T_END is set;
# a file that selects auto runs with auto and with its implicit partner alone.
# Prints one line per run from summary.json: integration wall time (s), accepted and rejected
# steps, residual evaluations, factorisations, the true peak tension (N) and the switches.
#
#   benches/auto_against_files.sh                 # every file in models/
#   T_END=2 benches/auto_against_files.sh models/kevlar-taut-rotating.toml
#
# Run from the repository root after `cargo build --release`. Wall times are one run each:
# compare a pair, not runs of different lines.
set -euo pipefail
bin=target/release/tether
out=${OUT:-target/auto-against-files}
files=("$@")
if [ ${#files[@]} -eq 0 ]; then
    files=(models/*.toml)
fi
mkdir -p "$out"
summary() {
    python3 - "$1" "$2" "$3" <<'PY'
import json, sys
d, name, label = sys.argv[1:]
s = json.load(open(d + "/summary.json"))
st = s["statistics"]
sw = st.get("switches", [])
print(f"{name:28s} {label:18s} {s['status']:9s} wall {st['wall_time']:8.3f} s  steps {st['steps']:7d}"
      f"  rejected {st['rejected_steps']:5d}  f {st['residual_evaluations']:8d}  LU {st['factorisations']:6d}"
      f"  peak {st['peak_tension']['value']:.6g} N  switches {len(sw)}")
PY
}
for f in "${files[@]}"; do
    name=$(basename "$f" .toml)
    method=$(sed -n 's/^integrator *= *"\([a-z0-9-]*\)".*/\1/p' "$f" | head -1)
    method=${method:-bdf}
    partner=esdirk547
    case $method in
        bdf|esdirk34|tr-bdf2|esdirk436|esdirk547) partner=$method ;;
    esac
    extra=()
    if [ -n "${T_END:-}" ]; then
        extra=(--t-end "$T_END")
    fi
    "$bin" simulate "$f" ${extra[@]+"${extra[@]}"} --out "$out/$name-file" > /dev/null 2>&1 || true
    summary "$out/$name-file" "$name" "$method"
    # The partner goes in through a copy of the file with solver.auto_implicit set (a file that
    # sets its own keeps it).
    copy="$out/$name-auto.toml"
    own=$(sed -n 's/^auto_implicit *= *"\([a-z0-9-]*\)".*/\1/p' "$f" | head -1)
    if [ "$method" = auto ]; then
        # The file selects auto: its implicit partner alone is the other run.
        partner=${own:-esdirk547}
        "$bin" simulate "$f" ${extra[@]+"${extra[@]}"} --integrator "$partner" --out "$out/$name-alone" > /dev/null 2>&1 || true
        summary "$out/$name-alone" "$name" "$partner alone"
        continue
    fi
    if [ -n "$own" ]; then
        cp "$f" "$copy"
        partner=$own
    else
        sed "s/^\[solver\]/[solver]\nauto_implicit = \"$partner\"/" "$f" > "$copy"
    fi
    "$bin" simulate "$copy" ${extra[@]+"${extra[@]}"} --integrator auto --out "$out/$name-auto" > /dev/null 2>&1 || true
    summary "$out/$name-auto" "$name" "auto ($partner)"
done
