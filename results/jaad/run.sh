#!/usr/bin/env bash
# Reproduces results/jaad/: real JAAD annotations (no videos: trajectory + local context, no frames or
# flow) -> shards -> the chosen model on the default and ptinet70 splits -> ptinet and pie protocols ->
# ablations on the default split's validation set -> figures. The ablations use the shards and the
# chosen default run of `main`.
#
#   bash results/jaad/run.sh                 # everything (about 1.5 h on a busy 2-core CPU)
#   bash results/jaad/run.sh main            # only shards + the two chosen runs + their evaluations
#   JAAD_TAR=path/JAAD-annotations.tar.xz WORK=/tmp/jaad_work bash results/jaad/run.sh
#
# Same command, same seed -> same numbers (tests/test_reproducible.py checks it on a small slice).
# Sizes depart from the paper's (512 hidden, batch 4, lr 1e-4, 200 epochs: ~10 h a run on this CPU):
# 128 hidden, batch 32, lr 1e-3, 10 epochs, so that a run fits in ~20 min on one core.
set -euo pipefail
cd "$(dirname "$0")/../.."
RES=results/jaad
WORK=${WORK:-$RES/work}                         # git-ignored (results/jaad/.gitignore)
JAAD_TAR=${JAAD_TAR:-../shared/data/jaad/JAAD-annotations.tar.xz}
SHARDS=$WORK/shards
RUNS=$WORK/runs
WHAT=${1:-all}
FIGURE_CLIP=${FIGURE_CLIP:-video_0251}              # a clip of the default split's test set

SIZE=(--hidden 128 --decoder-hidden 128 --batch-size 32 --lr 1e-3 --epochs 10 --seed 0 --threads 1 --no-progress)
MAIN=("${SIZE[@]}" --trajectory-output residual_cv --train-stride 8 --keep-crossing-obs --no-vae)  # chosen on val

shards() {
    if [ ! -d "$SHARDS" ]; then
        mkdir -p "$WORK/src"
        tar -xJf "$JAAD_TAR" -C "$WORK/src"
        ptinet-prep extract --dataset jaad --root "$WORK/src/JAAD" --out "$SHARDS" --no-frames --jobs 1
    fi
    ptinet-prep verify "$SHARDS"
}

train() {  # train NAME ARGS...: a fresh run, a killed one resumed, a finished one (marked done) left as it is
    local name=$1; shift
    [ -f "$RUNS/$name/done" ] && return
    local resume=()
    [ -f "$RUNS/$name/last.pt" ] && resume=(--resume)
    ptinet train "$SHARDS" --out "$RUNS/$name" "$@" "${resume[@]}"
    touch "$RUNS/$name/done"
}

main_runs() {
    mkdir -p "$RUNS"
    train default "${MAIN[@]}" --scheme default
    train ptinet70 "${MAIN[@]}" --scheme ptinet70
    for run in default ptinet70; do
        python "$RES/slim_checkpoint.py" "$RUNS/$run/best.pt" "$RES/best_${run}.pt"  # no optimiser state: < 25 MB
        for protocol in ptinet pie; do
            ptinet evaluate "$SHARDS" --checkpoint "$RES/best_${run}.pt" --split-scheme "$run" --protocol "$protocol" \
                --samples 0 --no-progress --json "$RES/eval_${run}_${protocol}.json" \
                --markdown "$RES/eval_${run}_${protocol}.md" > /dev/null
        done
        cp "$RUNS/$run/metrics.jsonl" "$RES/metrics_${run}.jsonl"
        ptinet render curves "$RUNS/$run/metrics.jsonl" --out "$RES/curves_${run}.png"
    done
    ptinet render window "$SHARDS" --checkpoint "$RES/best_default.pt" --clip "$FIGURE_CLIP" --out "$RES/window_default.png"
    python "$RES/summary.py" "$RES" > /dev/null
}

ablations() {  # default split, chosen by validation: each row changes one thing
    mkdir -p "$RUNS"
    train abl_velocity "${SIZE[@]}"                                       # the paper's output: velocities
    train abl_residual "${SIZE[@]}" --trajectory-output residual_cv       # + residual on constant velocity
    train abl_residual_novae "${SIZE[@]}" --trajectory-output residual_cv --no-vae
    train abl_residual_noego "${SIZE[@]}" --trajectory-output residual_cv --no-ego
    train abl_residual_nocontext "${SIZE[@]}" --trajectory-output residual_cv --no-behaviour --no-scene \
        --no-attributes --no-ego
    train main_vae "${SIZE[@]}" --trajectory-output residual_cv --train-stride 8 --keep-crossing-obs
    train main_novae_nocontext "${MAIN[@]}" --no-behaviour --no-scene --no-attributes --no-ego
    mkdir -p "$WORK/abl"
    for run in abl_velocity abl_residual abl_residual_novae abl_residual_noego abl_residual_nocontext main_vae default \
            main_novae_nocontext; do
        ptinet evaluate "$SHARDS" --checkpoint "$RUNS/$run/best.pt" --split val --samples 0 --no-progress \
            --baseline constant_velocity --json "$WORK/abl/$run.json" > /dev/null
    done
    python "$RES/ablation.py" "$WORK/abl" "$RUNS" --out "$RES/ablation.md"
}

shards
case "$WHAT" in
    main) main_runs ;;
    ablations) ablations ;;
    all) main_runs; ablations ;;
    *) echo "usage: run.sh [all|main|ablations]" >&2; exit 2 ;;
esac
