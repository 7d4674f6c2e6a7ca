#!/usr/bin/env bash
# record_run_sh.sh RUN_SH: every `ptinet train`, `evaluate`, python, ptinet and cp command that RUN_SH (the retired
# experiments/jaad/run.sh) runs in each of its subcommands, one tab-separated line each, without running any: its
# functions are sourced and those commands replaced by stubs that print their argv (run_sh_record.py reads them).
set -euo pipefail
run_sh=$1
cd "$(dirname "$0")/../.."
body=$(mktemp)
sed '/^\[ "\$WHAT" = ece_floor \]/,$d' "$run_sh" | sed 's/^cd "\$(dirname "\$0")\/..\/.."$/:/' > "$body"
unset WORK SEED_SPLITS SEEDS PTINET_SEEDS JOBS CV_FOLDS PTINET_ALL_TEST
# every seed and split the committed checkpoints were trained at (run.sh's defaults train a part of them)
export MAIN_SEEDS="0 1 2" HORIZON_SPLITS="default ptinet70"
set +u
# shellcheck disable=SC1090
source "$body"
set -u
bare=$(mktemp -d)  # cv trains only folds without a report: as seen from an empty record, named as the real one
trap 'rm -rf "$body" "$bare"' EXIT
emit() {  # emit KIND ARG...: one line, SUB KIND ARG... separated by tabs
    local IFS=$'\t'
    echo "$SUB	$*" | sed "s|$bare|experiments/jaad|g"
}
train() { local name=$1; shift; emit train "$SHARDS" --out "$RUNS/$name" "$@"; }
spawn() { train "$@"; }
wait_all() { :; }
evaluate() { emit evaluate "$@"; }
untried() { shift; printf '%s\n' "$@"; }  # every row, as on a fresh record
python() { emit python "$@"; }
ptinet() { emit ptinet "$@"; }
cp() { emit cp "$@"; }
mkdir() { :; }
for SUB in main seeds realtime benchmarks ablations tries tries_ptinet ptinet_joint ptinet_all ptinet_all70 horizons cv \
           pcpa_unweighted pcpa_sample evaluate calibrate rescore_pcpa default_readers unknown; do
    case "$SUB" in
        main) main_runs ;;
        evaluate) evaluations ;;
        calibrate) calibrated 2>/dev/null || true ;;
        ptinet_all) PTINET_ALL_TEST=1 ptinet_all ;;
        cv) RES=$bare cv ;;
        *) "$SUB" ;;
    esac
done
