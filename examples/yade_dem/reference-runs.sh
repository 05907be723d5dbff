#!/usr/bin/env bash
# The runs of docs/yade-reference.md: the issue-18 damage cases (configs/sweeps/damage.toml,
# Mono 100 seeds 100-102 and Mono 1000 seeds 1000-1002 at strength 2e-3 and 1e-3) again with
# Yade's JCFpm as it is (its broken contacts re-formed), plus the variants of the cause studies,
# all with the rules in force when docs/yade-reference.md was measured (dem-proc then defaulted
# to contact_after_break = "bonding-overlap" and follow_cascades = false; both are set here on
# every run so that the script reproduces those tables under today's defaults). Usage:
#   examples/yade_dem/reference-runs.sh SWEEP_DIR OUT_DIR GROUP...
# SWEEP_DIR is `orchestrator sweep configs/sweeps/damage.toml --out SWEEP_DIR`'s directory;
# GROUP is one of: yade, check20 (both engines at [dem] check_interval = 20), keep (Yade with
# contact_after_break = "bonding-overlap", i.e. neverErase: dem-proc's rule then), maxforce (--max-force-tolerance 0.1), loaded (--xi-denominator
# loaded), absolute (--absolute-fallback: dem-proc's stopping rule); add m100 or m1000 to
# restrict the aggregate. Each run lands in
# OUT_DIR/<group>/<aggregate>-<seed>-<strength>; a run whose run.json says completed is skipped.
# Runs at nice 19, one at a time; DRYSIM_ORCHESTRATOR names the orchestrator binary.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
sweep="$1"; out="$2"; shift 2
aggregates="mono1000 mono100"
groups=()
for g in "$@"; do
    case "$g" in
        m100) aggregates="mono100" ;;
        m1000) aggregates="mono1000" ;;
        *) groups+=("$g") ;;
    esac
done
one() {  # group engine aggregate seed strength [set...] [-- adapter options]
    local group=$1 engine=$2 agg=$3 seed=$4 strength=$5; shift 5
    local dir="$out/$group/$agg-$seed-$strength"
    grep -qs '"status": "completed"' "$dir/run.json" && return 0
    rm -rf "$dir"; mkdir -p "$out/$group"
    nice -n 19 python3 "$here/reference.py" run "$sweep/$agg/default/seed-$seed/strength-$strength" \
        "$dir" --engine "$engine" "$@" > "$dir.log" 2>&1 || echo "FAILED $dir (see $dir.log)" >&2
}
# The stopping rule of those runs, and each engine's contact after a break in them.
earlier="--set dem.follow_cascades=false"
jcfpm="$earlier --set dem.contact_after_break=\"reformed\""
dem_proc_rule="$earlier --set dem.contact_after_break=\"bonding-overlap\""
for group in "${groups[@]}"; do
    for agg in $aggregates; do
        if [[ $agg == mono100 ]]; then seeds="100 101 102"; else seeds="1000 1001 1002"; fi
        for strength in 2e-3 1e-3; do
            for seed in $seeds; do
                case "$group" in
                    yade) one yade yade "$agg" "$seed" "$strength" $jcfpm ;;
                    check20)
                        one check20-dem-proc dem-proc "$agg" "$seed" "$strength" $dem_proc_rule --set dem.check_interval=20
                        one check20-yade yade "$agg" "$seed" "$strength" $jcfpm --set dem.check_interval=20 ;;
                    keep) one keep yade "$agg" "$seed" "$strength" $dem_proc_rule ;;
                    maxforce) one maxforce yade "$agg" "$seed" "$strength" $jcfpm -- --max-force-tolerance 0.1 ;;
                    loaded) one loaded yade "$agg" "$seed" "$strength" $jcfpm -- --xi-denominator loaded ;;
                    absolute) one absolute yade "$agg" "$seed" "$strength" $jcfpm -- --absolute-fallback ;;
                    *) echo "unknown group $group" >&2; exit 2 ;;
                esac
            done
        done
    done
done
