#!/usr/bin/env bash
# Reproduces experiments/jaad/: real JAAD annotations (no videos: trajectory + local context, no frames or
# flow) -> shards -> the chosen model on the default and ptinet70 splits -> ptinet and pie protocols ->
# ablations on the default split's validation set -> figures. The ablations use the shards and the
# chosen default run of `main`.
#
#   JOBS=2 bash experiments/jaad/run.sh          # everything (about 3 h on a 2-core CPU: ~310 min of one-core training, and 4 more runs of MAIN for `seeds`; JOBS=1: twice that)
#   bash experiments/jaad/run.sh main            # only shards + the chosen runs (1.5 s, 0.5 s, loss-averaged; two splits) + their evaluations
#   bash experiments/jaad/run.sh seeds           # MAIN again with seeds 1 and 2 (MAIN_SEEDS="1 2"), both splits: summary.py's mean [min, max]
#                                            # (MAIN_SEEDS="0 1 2" SEED_SPLITS=ptinet70: every seed of one split anew, at one commit)
#   bash experiments/jaad/run.sh evaluate        # only the evaluations of the committed checkpoints (after an evaluator change)
#   bash experiments/jaad/run.sh benchmarks      # the ptinet, pie and pcpa benchmarks, both input sets, SEEDS="0 1" (benchmarks.md; PTINET_SEEDS="0 1 2" for ptinet-e20es)
#   bash experiments/jaad/run.sh unknown         # the chosen model on val with motion_direction unknown (ablation_unknown.md)
#   bash experiments/jaad/run.sh tries           # what was tried on val for the unmet benchmark goals (tries.md; ~1 h of one core)
#   bash experiments/jaad/run.sh tries_ptinet    # what was tried on val for the joint model's goals (tries_ptinet.md)
#   bash experiments/jaad/run.sh calibrate       # the committed crossing models calibrated on val, scored again on test
#   bash experiments/jaad/run.sh realtime        # --preset realtime's model (issue 29) at PTINET_SEEDS, scored on test
#   bash experiments/jaad/run.sh rescore_pcpa    # the committed pcpa reports scored again from their checkpoints (no training)
#   bash experiments/jaad/run.sh rescore_published # issue 46: the committed pcpa and pie test reports scored again on the
#                                            # published code's samples and windows, headline rows first (no training)
#   bash experiments/jaad/run.sh ptinet_joint    # issue 27: the observable ptinet model whose crossing reads the trajectory, 3 seeds
#   bash experiments/jaad/run.sh ptinet_all      # issue 27: the annotated ptinet model also trained on bystanders, 3 seeds, on val
#                                            # (PTINET_ALL_TEST=1: and on test)
#   bash experiments/jaad/run.sh ptinet_all70    # issue 27: ptinet_all's set-up on ptinet70, 3 seeds, on test (summary.md)
#   bash experiments/jaad/run.sh horizons        # issue 27's goal 4: the 0.5 s and 1.0 s alternatives at PTINET_SEEDS on HORIZON_SPLITS
#   bash experiments/jaad/run.sh default_readers # the figure, benchmark rows and val studies that read best_default*.pt, again
#   bash experiments/jaad/run.sh cv              # issue 27: CV_TRIES set-ups on the default split's 4 cross-validation folds (cv.md)
#   bash experiments/jaad/run.sh cv_blend        # issue 27: a regression's logit averaged with cv's window_joint fold models' (cv_blend.md)
#   bash experiments/jaad/run.sh ece_floor       # issue 28: each ptinet-protocol test ECE, its sampling floor, a Platt fit on test (ece_floor.md)
#   bash experiments/jaad/run.sh pcpa_unweighted # issue 28: the JAAD_all joint model with unweighted crossing BCE, 2 seeds, val and test
#   bash experiments/jaad/run.sh pcpa_sample     # issue 28: that model with the sample-level crossing head, 2 seeds, val and test
#   JAAD_TAR=path/JAAD-annotations.tar.xz WORK=/tmp/jaad_work bash experiments/jaad/run.sh
#
# Same command, same seed -> same numbers on one machine and build (torch version, CPU kind, thread count;
# tests/test_reproducible.py checks it on a small slice); on another, expect differences of the size between
# seeds (`seeds`), which is why summary.md gives the mean [min, max] over seeds 0, 1 and 2.
# Sizes depart from the paper's (512 hidden, batch 4, lr 1e-4, 200 epochs: ~10 h a run on this CPU):
# 128 hidden, batch 32, lr 1e-3, 10 epochs, so that a run fits in 9-17 min on one core (stride 2).
set -euo pipefail
cd "$(dirname "$0")/../.."
RES=experiments/jaad
CKPT=${CKPT:-results/jaad}  # the checkpoints stay outside the lab record (results/jaad/README.md)
WORK=${WORK:-$RES/work}                         # git-ignored (experiments/jaad/.gitignore)
JAAD_TAR=${JAAD_TAR:-../shared/data/jaad/JAAD-annotations.tar.xz}
SHARDS=${SHARDS:-$WORK/shards_all}              # every pedestrian: the pie protocol's; ptinet scores behavioural ones
                                                # (SHARDS_READY=1: given built, never extracted again)
RUNS=$WORK/runs
WHAT=${1:-all}
FIGURE_CLIP=${FIGURE_CLIP:-video_0251}              # a clip of the default split's test set

# --preset paper: every switch that departs from the paper is written out below, so that these runs stay what
# they were when `ptinet train`'s own default moves (the lean preset: MAIN, PIE_RUN with PIE_TRIED_20, PCPA_RUN
# with PCPA_ALL_TRIED_20).
SIZE=(--preset paper --hidden 128 --decoder-hidden 128 --batch-size 32 --lr 1e-3 --epochs 10 --seed 0 --threads 1
      --no-progress)
# What validation chose, step by step (ablation.md): each group of switches is one row of the path there.
RESIDUAL=(--trajectory-output residual_cv)
DENSE=(--train-stride 8 --keep-crossing-obs)
INTENT=(--onset-only --pos-weight 4)
REFERENCE=("${SIZE[@]}" "${RESIDUAL[@]}" --no-vae "${DENSE[@]}" --trajectory-loss displacement "${INTENT[@]}" --mirror
           --lambda-traj 10 --best-by val_ade)      # the one-change ablations are measured around this one
MAIN=("${REFERENCE[@]}" --train-stride 2)             # chosen: the reference with 4x the training windows
SHORT=("${MAIN[@]}" --horizon 0.5)                   # the 0.5 s figures: the same, trained for 0.5 s (better on val)
MIDDLE=("${MAIN[@]}" --loss-horizon 0.5 --loss-horizon 1.0)  # the 1.0 s figures where it is better on val (summary.py)
# The pie protocol's benchmark (benchmarks.md): the chosen set-up trained on the protocol's own windows
# (obs 15, 45 future frames, every pedestrian, starts every 7 frames: 16923 windows) for 3 epochs, with
# each input set and two seeds (SEEDS="0 1").
PIE_RUN=("${SIZE[@]}" "${RESIDUAL[@]}" --no-vae --trajectory-loss displacement --mirror --lambda-traj 10
         --best-by val_ade --protocol pie --epochs 3 --scheme default)
# The PCPA benchmark's own samples (16 frames ending 1-2 s before the event, class-weighted BCE), one model per
# subset as the benchmark trains them: JAAD_all (every pedestrian) and JAAD_beh (--no-train-all-pedestrians).
# F joins the decoders' input at every step: over the 60-step horizon the intention decoder otherwise forgets
# F and its highest probability (the sample's score) drifts to one value for every sample (AUC 0.50 for the
# observable pie-window model); on JAAD_all observable samples this lifted a 512-sample probe's AUC after
# 100 steps from 0.62 to 0.77 (a check on train samples, not on val or test).
PCPA_RUN=("${SIZE[@]}" "${RESIDUAL[@]}" --no-vae --trajectory-loss displacement --mirror --best-by val_bce
          --decoder-feature every_step --protocol pcpa --epochs 3 --scheme default)
# The observable JAAD_beh model with what validation chose in `tries` (tries.md: val AUC 0.39 -> 0.68): 10 epochs
# and no trajectory loss (with it, the 2283 samples' model stayed at the prior; why is not established). Its own
# row (pcpa-beh-e10t0) beside the PCPA_RUN one, so benchmarks.md shows both.
PCPA_BEH_TRIED=(--no-train-all-pedestrians --epochs 10 --lambda-traj 0)
# The same for the observable pie and JAAD_all rows (tries.md, where the tries use these arrays), each its own
# row beside the set-up it extends: pie with 10 epochs and F at every decoder step (val MSE@45 1273 -> 1137 at
# seed 0, 1256 -> 1088 at seed 1), JAAD_all with 10 epochs (val F1 0.61 -> 0.68 at seed 0, 0.61 -> 0.65 at seed 1).
PIE_TRIED=(--epochs 10 --decoder-feature every_step)
PIE_TRIED_20=(--epochs 20 --decoder-feature every_step)  # twice as long: val MSE@45 1137 -> 911, 1088 -> 940 (~40 min a run)
PCPA_ALL_TRIED=(--epochs 10)
PCPA_ALL_TRIED_20=(--epochs 20)  # twice as long: val F1 0.68 -> 0.74 and 0.65 -> 0.67 (~30 min a run)
# A JAAD_all model for lists that observe 15 frames (issue 28: 7 % of an outside list's rows had 15 frames of
# history, too few for a 16-frame model): the pcpa-all-e20 set-up with PCPA's obs_length at 15.
PCPA_OBS15=(--obs-len 15)
# Issue 28's tries (tries.md): the JAAD_all model whose intention decoder also reads the decoded trajectory
# (val JAAD_all F1 0.737 -> 0.727 at seed 0, 0.673 -> 0.709 at seed 1; AUC 0.940 -> 0.941, 0.945 -> 0.956), and
# the JAAD_beh model fine-tuned from it at lr 1e-4 on JAAD_beh's own samples (val JAAD_beh AUC 0.78 at both
# seeds; the best JAAD_beh model before, pcpa-beh-e10t0, 0.68 at seed 0).
PCPA_JOINT=(--crossing-reads-trajectory)
# and its crossing BCE unweighted, in place of the benchmark's class weights (tries.md: val JAAD_all F1 0.734 -> 0.745
# at seed 0, 0.715 -> 0.719 at seed 1; AUC 0.941 -> 0.955, 0.956 -> 0.948): `run.sh pcpa_unweighted` scores it on test
PCPA_UNWEIGHTED=(--no-class-weights)
# and with the sample-level crossing head (one logit a sample, from F and the trajectory decoder's last state; tries.md:
# val JAAD_all F1 0.745 -> 0.717 at seed 0, 0.719 -> 0.751 at seed 1, the mean 0.732 -> 0.734; AUC 0.955 -> 0.937,
# 0.948 -> 0.947): higher on the mean F1, the rule the earlier choices followed, so `run.sh pcpa_sample` scores it on test
PCPA_SAMPLE=(--crossing-head sample)
PCPA_BEH_FT=(--no-train-all-pedestrians --crossing-reads-trajectory --lr 1e-4)
# The ptinet protocol's observable model with what made the pie row (issue 27's first try): 20 epochs, F at
# every decoder step.
PTINET_E20ES=(--epochs 20 --decoder-feature every_step)
# and its intention decoder also reading the decoded trajectory (the joint claim; tries_ptinet.md at seeds 0 and 1:
# val window AUC 0.753 -> 0.769 and 0.719 -> 0.752, ADE at 1.5 s 0.743 -> 0.772 and 0.743 -> 0.754 x constant
# velocity: better crossing, the goal still open, for a worse trajectory)
PTINET_E20ESJ=("${PTINET_E20ES[@]}" --crossing-reads-trajectory)
# Issue 27's annotated trajectory goal: MAIN also trained on the bystanders' windows (4x the windows at stride 2)
PTINET_ALL=(--train-all-pedestrians)
# Issue 27's crossing goals: the crossing head trained on what the per-window metrics judge, one BCE a window of its
# highest step logit against crossing anywhere in the horizon, in place of a BCE at each of the 45 steps
PTINET_WINDOW=(--crossing-target window)
# Issue 29: the real-time candidates, main's set-up with fewer units and one encoder layer (tries_ptinet.md)
REALTIME_32=(--hidden 32 --decoder-hidden 32 --layers 1)
REALTIME_64=(--hidden 64 --decoder-hidden 64 --layers 1)
REALTIME_64L2=(--hidden 64 --decoder-hidden 64)  # two encoder layers, as lean
MAIN_SEEDS=${MAIN_SEEDS:-1 2}                  # `seeds`: MAIN's seeds (runs default_s1, ...; seed 0 replaces main_runs')
SEED_SPLITS=${SEED_SPLITS:-default ptinet70}        # `seeds`: the splits MAIN_SEEDS are trained on
SEEDS=${SEEDS:-0 1}
PTINET_SEEDS=${PTINET_SEEDS:-0 1 2}                 # the ptinet-protocol rows' seeds (issue 27 asks for 3)
HORIZON_SPLITS=${HORIZON_SPLITS:-ptinet70}          # `horizons`: the splits whose alternatives get PTINET_SEEDS
JOBS=${JOBS:-1}                                     # trainings at once (1 thread each); JOBS=2 on 2 cores

shards() {  # extract resumes: a rerun redoes only clips whose inputs or the shards' contents changed
    if [ ! -d "$WORK/src/JAAD" ]; then
        mkdir -p "$WORK/src"
        tar -xJf "$JAAD_TAR" -C "$WORK/src"
    fi
    ptinet-prep extract --dataset jaad --root "$WORK/src/JAAD" --out "$SHARDS" --no-frames --all-pedestrians --jobs 1 \
        --no-progress > /dev/null
    ptinet-prep verify "$SHARDS" --no-progress
}

train() {  # train NAME ARGS...: a fresh run, a killed one resumed, a finished one (marked done) left as it is
    local name=$1; shift
    [ -f "$RUNS/$name/done" ] && return
    local resume=()
    [ -f "$RUNS/$name/last.pt" ] && resume=(--resume)
    ptinet train "$SHARDS" --out "$RUNS/$name" "$@" "${resume[@]}" > "$RUNS/$name.log" 2>&1 \
        || { echo "training $name failed: see $RUNS/$name.log" >&2; return 1; }
    touch "$RUNS/$name/done"
}

spawn() {  # train in the background, at most $JOBS at once
    while [ "$(jobs -rp | wc -l)" -ge "$JOBS" ]; do wait -n; done
    train "$@" &
}

wait_all() {  # wait for every spawned training; fail if one failed
    while [ -n "$(jobs -rp)" ]; do wait -n; done
    wait
}

seed_suffix() {  # seed_suffix SEED: "" for seed 0, "_sK" for seed K (best_<model>[_sK].pt, its reports)
    [ "$1" = 0 ] || echo "_s$1"
}

keep_curves() {  # keep_curves RUN_DIR SPLIT: the run's metrics and their curves, committed as the split's
    cp "$1/metrics.jsonl" "$RES/metrics_$2.jsonl"
    ptinet render curves "$1/metrics.jsonl" --out "$RES/curves_$2.png"
}

evaluate() {  # evaluate CHECKPOINT SCHEME PROTOCOL SPLIT JSON [MARKDOWN]
    local md=()
    [ -n "${6:-}" ] && md=(--markdown "$6")
    ptinet evaluate "$SHARDS" --checkpoint "$1" --split-scheme "$2" --protocol "$3" --split "$4" --samples 0 \
        --threshold val --threads 1 --no-progress --json "$5" "${md[@]}" > /dev/null
    if [ "$4" = test ]; then  # every look at test is counted (test_evaluations.py lists them); WHY says what for
        printf '{"when": "%s", "report": "%s", "protocol": "%s", "scheme": "%s", "split": "%s", "checkpoint": "%s", "sha256": "%s", "why": "%s"}\n' \
            "$(date -u +%Y-%m-%dT%H:%M:%SZ)" "$5" "$3" "$2" "$4" "$(basename "$1")" "$(sha256sum "$1" | cut -c1-12)" \
            "${WHY:-}" >> "$RES/test_log.jsonl"
    fi
}

main_runs() {
    mkdir -p "$RUNS"
    spawn default "${MAIN[@]}" --scheme default
    spawn ptinet70 "${MAIN[@]}" --scheme ptinet70
    spawn default_h05 "${SHORT[@]}" --scheme default
    spawn ptinet70_h05 "${SHORT[@]}" --scheme ptinet70
    spawn default_lh "${MIDDLE[@]}" --scheme default
    spawn ptinet70_lh "${MIDDLE[@]}" --scheme ptinet70
    wait_all
    for model in default ptinet70 default_h05 ptinet70_h05 default_lh ptinet70_lh; do
        python "$RES/slim_checkpoint.py" "$RUNS/$model/best.pt" "$CKPT/best_$model.pt"  # no optimiser state: < 25 MB
    done
    evaluations
    for run in default ptinet70; do
        keep_curves "$RUNS/$run" "$run"
    done
    window_figure
}

window_figure() {
    ptinet render window "$SHARDS" --checkpoint "$CKPT/best_default.pt" --clip "$FIGURE_CLIP" --out "$RES/window_default.png"
}

default_readers() {  # what reads best_default*.pt beside its own reports, redone after `seeds` trains them anew on
    # default (MAIN_SEEDS="0 1 2" SEED_SPLITS=default); `ablations` is not (it trains its 40 runs again)
    window_figure
    benchmark_main
    unknown
    calibration_studies
}

score() {  # score MODEL SCHEME SUFFIX PROTOCOL...: best_MODEL[SUFFIX].pt (SUFFIX "" for seed 0, _sK) on val, ptinet
    # protocol (what chooses between models, summary.py), and on test under each PROTOCOL, named as summary.py reads
    # them; seed 0's test reports also get their markdown
    local model=$1 scheme=$2 suffix=$3 protocol md; shift 3
    evaluate "$CKPT/best_$model$suffix.pt" "$scheme" ptinet val "$RES/val_$model${suffix}_ptinet.json"
    for protocol in "$@"; do
        md=$([ -n "$suffix" ] || echo "$RES/eval_${model}_$protocol.md")
        evaluate "$CKPT/best_$model$suffix.pt" "$scheme" "$protocol" test "$RES/eval_$model${suffix}_$protocol.json" "$md"
    done
}

evaluations() {  # the committed checkpoints of every seed scored as the results report them (alone: `run.sh evaluate`)
    local run model ckpt suffix
    for run in default ptinet70; do
        for model in "$run" "${run}_h05" "${run}_lh"; do
            for ckpt in "$CKPT/best_$model.pt" "$CKPT/best_${model}"_s[0-9]*.pt; do
                [ -f "$ckpt" ] || continue  # the glob itself where no seed k was committed
                suffix=${ckpt#"$CKPT/best_$model"}
                if [ "$model" = "$run" ]; then
                    score "$model" "$run" "${suffix%.pt}" ptinet pie
                else  # the one-horizon alternatives: the ptinet protocol only
                    score "$model" "$run" "${suffix%.pt}" ptinet
                fi
            done
        done
    done
    python "$RES/summary.py" "$RES" > /dev/null
}

seeds() {  # MAIN with the seeds of MAIN_SEEDS on SEED_SPLITS: one run is one draw (issue 20), summary.py averages them;
    # seed 0 here replaces main_runs' own (issue 27: every seed of a row at one commit, MAIN_SEEDS="0 1 2"); on default,
    # what else reads best_default*.pt stays on the replaced checkpoints until `run.sh default_readers`
    mkdir -p "$RUNS"
    local seed run suffix
    for seed in $MAIN_SEEDS; do
        for run in $SEED_SPLITS; do
            spawn "${run}_s$seed" "${MAIN[@]}" --scheme "$run" --seed "$seed"
        done
    done
    wait_all
    for seed in $MAIN_SEEDS; do
        for run in $SEED_SPLITS; do
            suffix=$(seed_suffix "$seed")
            python "$RES/slim_checkpoint.py" "$RUNS/${run}_s$seed/best.pt" "$CKPT/best_$run$suffix.pt"
            score "$run" "$run" "$suffix" ptinet pie
            [ "$seed" != 0 ] || keep_curves "$RUNS/${run}_s0" "$run"  # seed 0's curves, as main_runs keeps them
        done
    done
    python "$RES/summary.py" "$RES" > /dev/null
}

realtime() {  # issue 29: --preset realtime's set-up (MAIN with REALTIME_64) on the default split at PTINET_SEEDS,
    # annotated (best_realtime*.pt, beside main's best_default*) and observable (what a car has online: the stream's)
    mkdir -p "$RUNS" "$RES/benchmarks"
    local seed suffix
    for seed in $PTINET_SEEDS; do
        spawn "realtime_s$seed" "${MAIN[@]}" --scheme default "${REALTIME_64[@]}" --seed "$seed"
        spawn "realtime_observable_s$seed" "${MAIN[@]}" --scheme default "${REALTIME_64[@]}" --inputs observable \
            --seed "$seed"
    done
    wait_all
    for seed in $PTINET_SEEDS; do
        suffix=$(seed_suffix "$seed")
        python "$RES/slim_checkpoint.py" "$RUNS/realtime_s$seed/best.pt" "$CKPT/best_realtime$suffix.pt"
        evaluate "$CKPT/best_realtime$suffix.pt" default ptinet test "$RES/benchmarks/eval_ptinet_annotated_realtime-s$seed.json"
        python "$RES/slim_checkpoint.py" "$RUNS/realtime_observable_s$seed/best.pt" "$CKPT/best_realtime_observable$suffix.pt"
        evaluate "$CKPT/best_realtime_observable$suffix.pt" default ptinet test \
            "$RES/benchmarks/eval_ptinet_observable_realtime-s$seed.json"
    done
    python "$RES/benchmarks.py" "$RES/benchmarks" --out "$RES/benchmarks.md" --readme README.md > /dev/null
}

benchmarks() {  # the ptinet, pie and pcpa protocols on the default split's test set, both input sets -> benchmarks.md
    mkdir -p "$RUNS" "$RES/benchmarks"
    local seed inputs
    for seed in $SEEDS; do
        for inputs in observable annotated; do
            spawn "pie_${inputs}_s$seed" "${PIE_RUN[@]}" --inputs "$inputs" --seed "$seed"
        done
    done
    for seed in $SEEDS; do
        for inputs in observable annotated; do
            if [ "$inputs" = observable ]; then  # the ptinet protocol's observable row (annotated: main's)
                spawn "ptinet_observable_s$seed" "${MAIN[@]}" --scheme default --inputs observable --seed "$seed"
            fi
            spawn "pcpa-all_${inputs}_s$seed" "${PCPA_RUN[@]}" --inputs "$inputs" --seed "$seed"
            spawn "pcpa-beh_${inputs}_s$seed" "${PCPA_RUN[@]}" --no-train-all-pedestrians --inputs "$inputs" --seed "$seed"
        done
        spawn "pcpa-beh-e10t0_observable_s$seed" "${PCPA_RUN[@]}" "${PCPA_BEH_TRIED[@]}" --inputs observable --seed "$seed"
        spawn "pcpa-all-e10_observable_s$seed" "${PCPA_RUN[@]}" "${PCPA_ALL_TRIED[@]}" --inputs observable --seed "$seed"
        spawn "pcpa-all-e20_observable_s$seed" "${PCPA_RUN[@]}" "${PCPA_ALL_TRIED_20[@]}" --inputs observable --seed "$seed"
        spawn "pcpa-all-obs15_observable_s$seed" "${PCPA_RUN[@]}" "${PCPA_ALL_TRIED_20[@]}" "${PCPA_OBS15[@]}" \
            --inputs observable --seed "$seed"
        spawn "pie-e10es_observable_s$seed" "${PIE_RUN[@]}" "${PIE_TRIED[@]}" --inputs observable --seed "$seed"
        spawn "pie-e20es_observable_s$seed" "${PIE_RUN[@]}" "${PIE_TRIED_20[@]}" --inputs observable --seed "$seed"
        spawn "pcpa-all-e20j_observable_s$seed" "${PCPA_RUN[@]}" "${PCPA_ALL_TRIED_20[@]}" "${PCPA_JOINT[@]}" \
            --inputs observable --seed "$seed"
    done
    for seed in $PTINET_SEEDS; do  # what tries_ptinet chose on val at seeds 0 and 1 (issue 27: a mean of 3 seeds)
        spawn "ptinet-e20es_observable_s$seed" "${MAIN[@]}" --scheme default --inputs observable "${PTINET_E20ES[@]}" \
            --seed "$seed"
    done
    wait_all
    for seed in $SEEDS; do  # fine-tuned from the JAAD_all model of its seed, so after it
        spawn "pcpa-beh-ft-e20j_observable_s$seed" "${PCPA_RUN[@]}" "${PCPA_BEH_FT[@]}" --inputs observable --seed "$seed" \
            --init-from "$RUNS/pcpa-all-e20j_observable_s$seed/best.pt"
    done
    wait_all
    local run
    for seed in $SEEDS; do
        for inputs in observable annotated; do
            python "$RES/slim_checkpoint.py" "$RUNS/pie_${inputs}_s$seed/best.pt" "$CKPT/benchmarks/best_pie_${inputs}_s$seed.pt"
            for protocol in pie pcpa; do
                evaluate "$CKPT/benchmarks/best_pie_${inputs}_s$seed.pt" default "$protocol" test \
                    "$RES/benchmarks/eval_${protocol}_${inputs}_s$seed.json"
            done
            if [ "$inputs" = observable ]; then  # the annotated model on ptinet windows is best_default.pt (main)
                python "$RES/slim_checkpoint.py" "$RUNS/ptinet_observable_s$seed/best.pt" "$CKPT/benchmarks/best_ptinet_observable_s$seed.pt"
                evaluate "$CKPT/benchmarks/best_ptinet_observable_s$seed.pt" default ptinet test \
                    "$RES/benchmarks/eval_ptinet_observable_ptinet-s$seed.json"
                for run in pie-e10es pie-e20es; do
                    python "$RES/slim_checkpoint.py" "$RUNS/${run}_observable_s$seed/best.pt" "$CKPT/benchmarks/best_${run}_observable_s$seed.pt"
                    evaluate "$CKPT/benchmarks/best_${run}_observable_s$seed.pt" default pie test \
                        "$RES/benchmarks/eval_pie_observable_${run}-s$seed.json"
                done
            fi
            local pcpa_runs=(pcpa-all pcpa-beh)
            [ "$inputs" = observable ] && pcpa_runs+=(pcpa-beh-e10t0 pcpa-all-e10 pcpa-all-e20 pcpa-all-obs15 pcpa-all-e20j
                                                      pcpa-beh-ft-e20j)
            for run in "${pcpa_runs[@]}"; do
                python "$RES/slim_checkpoint.py" "$RUNS/${run}_${inputs}_s$seed/best.pt" "$CKPT/benchmarks/best_${run}_${inputs}_s$seed.pt"
                evaluate "$CKPT/benchmarks/best_${run}_${inputs}_s$seed.pt" default pcpa test \
                    "$RES/benchmarks/eval_pcpa_${inputs}_${run}-s$seed.json"
            done
        done
    done
    for seed in $PTINET_SEEDS; do
        python "$RES/slim_checkpoint.py" "$RUNS/ptinet-e20es_observable_s$seed/best.pt" \
            "$CKPT/benchmarks/best_ptinet-e20es_observable_s$seed.pt"
        ptinet calibrate "$CKPT/benchmarks/best_ptinet-e20es_observable_s$seed.pt" "$SHARDS" --no-progress
        evaluate "$CKPT/benchmarks/best_ptinet-e20es_observable_s$seed.pt" default ptinet test \
            "$RES/benchmarks/eval_ptinet_observable_ptinet-e20es-s$seed.json"
    done
    benchmark_main
}

benchmark_main() {  # benchmarks.md's rows of the chosen ptinet-protocol model (annotated, best_default*.pt): its
    # ptinet reports and seed 0 under the pie and pcpa protocols
    for protocol in pie pcpa; do
        evaluate "$CKPT/best_default.pt" default "$protocol" test "$RES/benchmarks/eval_${protocol}_annotated_ptinet-windows.json"
    done
    main_ptinet_reports
    python "$RES/benchmarks.py" "$RES/benchmarks" --out "$RES/benchmarks.md" --readme README.md > /dev/null
}

main_ptinet_reports() {  # every seed's ptinet test report of best_default*.pt (scored by main_runs, seeds or
    # calibrate) copied under the name benchmarks.py reads
    cp "$RES/eval_default_ptinet.json" "$RES/benchmarks/eval_ptinet_annotated_ptinet-s0.json"
    local scored seed_of
    for scored in "$RES"/eval_default_s[0-9]*_ptinet.json; do
        [ -f "$scored" ] || continue
        seed_of=${scored##*_s}; seed_of=${seed_of%%_*}
        cp "$scored" "$RES/benchmarks/eval_ptinet_annotated_ptinet-s$seed_of.json"
    done
}

# Issue 28: the committed crossing models calibrated on val (`ptinet calibrate`: Platt scaling of the crossing
# logit, fitted on each run's own val windows and stored in the checkpoint), then scored again on test with the
# same commands as `main`, `seeds` and `benchmarks`, so that every report holds ECE, Brier and F1 at 0.5 beside
# F1 at the val threshold, and the ptinet-protocol reports the observable logistic regression too (issue 27).
CALIBRATED=(best_default best_default_s1 best_default_s2 benchmarks/best_ptinet_observable_s0
            benchmarks/best_ptinet_observable_s1 benchmarks/best_pcpa-all-e20_observable_s0
            benchmarks/best_pcpa-all-e20_observable_s1 benchmarks/best_pcpa-all-obs15_observable_s0
            benchmarks/best_pcpa-all-obs15_observable_s1)

untried() {  # untried DIR ROW...: the rows with neither a report DIR/<name>.json nor a row in DIR.md (tries.py keeps
    # rows whose reports are gone): a try is trained once, and a rerun trains only what was added
    local dir=$1 row name; shift
    for row in "$@"; do
        name=${row%%|*}
        [ -f "$dir/$name.json" ] || grep -qF "| $name |" "$dir.md" 2>/dev/null || printf '%s\n' "$row"
    done
}

tries_ptinet() {
    mkdir -p "$RUNS" "$RES/tries_ptinet"
    local row name seed todo  # ptinet_joint and ptinet_all write their reports from their own runs
    mapfile -t todo < <(untried "$RES/tries_ptinet" "${TRIES_PTINET[@]}")
    train_tries "${todo[@]}"
    for seed in "" _s1; do  # the annotated base: main's default run and its seed 1, scored on val by main and seeds
        cp "$RES/val_default${seed}_ptinet.json" "$RES/tries_ptinet/ptinet_annotated${seed/_s/_seed}.json"
    done
    for row in "${todo[@]}"; do
        name=${row%%|*}
        evaluate "$RUNS/try_$name/best.pt" default ptinet val "$RES/tries_ptinet/$name.json"
    done
    python "$RES/tries.py" "$RES/tries_ptinet" --out "$RES/tries_ptinet.md" --keep-earlier > /dev/null
}

calibrated() {
    local model seed suffix
    for model in "${CALIBRATED[@]}"; do
        [ -f "$RES/$model.pt" ] || { echo "no $RES/$model.pt: run \`run.sh benchmarks\` (or main/seeds) first" >&2; return 1; }
        ptinet calibrate "$RES/$model.pt" "$SHARDS" --no-progress
    done
    for seed in 0 1 2; do
        suffix=$(seed_suffix "$seed")
        evaluate "$CKPT/best_default$suffix.pt" default ptinet test "$RES/eval_default${suffix}_ptinet.json" \
            "$([ "$seed" = 0 ] && echo "$RES/eval_default_ptinet.md")"
    done
    main_ptinet_reports
    for seed in 0 1; do
        evaluate "$CKPT/benchmarks/best_ptinet_observable_s$seed.pt" default ptinet test \
            "$RES/benchmarks/eval_ptinet_observable_ptinet-s$seed.json"
        for model in pcpa-all-e20 pcpa-all-obs15; do
            evaluate "$CKPT/benchmarks/best_${model}_observable_s$seed.pt" default pcpa test \
                "$RES/benchmarks/eval_pcpa_observable_${model}-s$seed.json"
        done
    done
    python "$RES/benchmarks.py" "$RES/benchmarks" --out "$RES/benchmarks.md" --readme README.md > /dev/null
    python "$RES/summary.py" "$RES" > /dev/null
    calibration_studies
}

calibration_studies() {  # val only, from the committed checkpoints
    # could val have chosen a better calibration for the ptinet-protocol models? (cross-fitted on val only)
    python "$RES/calibration_val.py" "$SHARDS" "$RES"/best_default{,_s1,_s2}.pt \
        "$RES"/benchmarks/best_ptinet-e20es_observable_s{0,1}.pt "$RES"/benchmarks/best_ptinet-e20esj_observable_s{0,1,2}.pt \
        "$RES"/benchmarks/best_ptinet-all_annotated_s{0,1,2}.pt --out "$RES/calibration_val.md" > /dev/null
    # where those calibrated models put their threshold of best F1 (about half that F1, below 0.5; val only)
    python "$RES/threshold_val.py" "$SHARDS" "$RES"/benchmarks/best_ptinet-all_annotated_s{0,1,2}.pt \
        "$RES"/benchmarks/best_ptinet-e20esj_observable_s{0,1,2}.pt "$RES"/best_default{,_s1,_s2}.pt \
        --out "$RES/threshold_val.md" > /dev/null
}

# name|switches: the ablations, all on the default split and scored on its val set (ROWS in ablation.py
# says what each is compared with). The path from the paper's set-up to the reference (then `default`,
# the chosen run of main_runs, is the reference at stride 2), then one change each from the reference
# (a stride-2 run takes 4x as long), then the reference again with other seeds, then changes to `default`
# itself (d_*: stride 2 again).
ABLATIONS=(
    "p0_paper|"
    "p1_residual|${RESIDUAL[*]}"
    "p2_novae|${RESIDUAL[*]} --no-vae"
    "p3_dense|${RESIDUAL[*]} --no-vae ${DENSE[*]}"
    "p4_displacement|${RESIDUAL[*]} --no-vae ${DENSE[*]} --trajectory-loss displacement"
    "p5_onset|${RESIDUAL[*]} --no-vae ${DENSE[*]} --trajectory-loss displacement ${INTENT[*]}"
    "p6_mirror|${RESIDUAL[*]} --no-vae ${DENSE[*]} --trajectory-loss displacement ${INTENT[*]} --mirror"
    "p7_weight|${RESIDUAL[*]} --no-vae ${DENSE[*]} --trajectory-loss displacement ${INTENT[*]} --mirror --lambda-traj 10"
    "reference|"
    "c_vae|--vae"
    "c_multihorizon|--train-min-horizon 0.5"
    "c_box_last|--box-input last"
    "c_velocity|--trajectory-output velocity"
    "c_dropout|--dropout 0.2"
    "c_noego|--no-ego"
    "c_nobehaviour|--no-behaviour"
    "c_noscene|--no-scene"
    "c_noattributes|--no-attributes"
    "c_nocontext|--no-behaviour --no-scene --no-attributes --no-ego"
    "c_appearance|--appearance"
    "c_all_pedestrians|--train-all-pedestrians"
    "c_lr2|--lr 2e-3"
    "c_weight_decay0|--weight-decay 0"
    "c_batch64|--batch-size 64 --lr 2e-3"
    "c_hidden64|--hidden 64 --decoder-hidden 64"
    "c_seed1|--seed 1"
    "c_seed2|--seed 2"
    "c_loss_horizons|--loss-horizon 0.5 --loss-horizon 1.0"
    "c_loss_horizons_seed1|--loss-horizon 0.5 --loss-horizon 1.0 --seed 1"
    "c_loss_horizons_seed2|--loss-horizon 0.5 --loss-horizon 1.0 --seed 2"
    "d_horizon10|--train-stride 2 --horizon 1.0"
    "d_epochs15|--train-stride 2 --epochs 15"
    "d_seed1|--train-stride 2 --seed 1"
    "d_horizon10_seed1|--train-stride 2 --horizon 1.0 --seed 1"
    "d_loss_horizons_seed1|--train-stride 2 --loss-horizon 0.5 --loss-horizon 1.0 --seed 1"
    "d_noscene|--train-stride 2 --no-scene"
    "d_noscene_seed1|--train-stride 2 --no-scene --seed 1"
    "d_every_step|--train-stride 2 --decoder-feature every_step"
    "d_every_step_seed1|--train-stride 2 --decoder-feature every_step --seed 1"
    "d_lambda30|--train-stride 2 --lambda-traj 30"
    "d_lambda30_seed1|--train-stride 2 --lambda-traj 30 --seed 1"
    "d_every_step_epochs5|--train-stride 2 --decoder-feature every_step --epochs 5"
    "d_every_step_epochs5_seed1|--train-stride 2 --decoder-feature every_step --epochs 5 --seed 1"
)

ablations() {
    mkdir -p "$RUNS" "$WORK/abl"
    local row name switches
    for row in "${ABLATIONS[@]}"; do
        name=${row%%|*}; switches=${row#*|}
        if [[ $name == p* ]]; then
            spawn "$name" "${SIZE[@]}" $switches                # the path: the paper's set-up plus these
        else
            spawn "$name" "${REFERENCE[@]}" $switches           # the reference, one thing changed
        fi
    done
    wait_all
    for name in default default_h05 default_lh; do  # main_runs scored these on val already, with the same command
        [ -f "$WORK/abl/$name.json" ] || cp "$RES/val_${name}_ptinet.json" "$WORK/abl/$name.json"
    done
    for row in "${ABLATIONS[@]}"; do
        name=${row%%|*}
        [ -f "$WORK/abl/$name.json" ] || evaluate "$RUNS/$name/best.pt" default ptinet val "$WORK/abl/$name.json"
    done
    python "$RES/ablation.py" "$WORK/abl" "$RUNS" --out "$RES/ablation.md"
    python "$RES/seed_ensemble.py" "$SHARDS" "$RUNS"/{reference,c_seed1,c_seed2}/best.pt --out "$RES/seed_ensemble.md" > /dev/null
}

unknown() {  # the chosen model (annotated inputs) scored on val with JAAD's motion_direction unknown -> ablation_unknown.md
    # motion_direction (LAT/LONG) is one annotation for the whole track, so it describes the future (issue 20).
    mkdir -p "$WORK/abl"
    local args=(--checkpoint "$CKPT/best_default.pt" --split-scheme default --protocol ptinet --split val --samples 0
                --threshold val --no-progress)
    ptinet evaluate "$SHARDS" "${args[@]}" --json "$WORK/abl/unknown_full.json" > /dev/null
    ptinet evaluate "$SHARDS" "${args[@]}" --unknown attributes.motion_direction --json "$WORK/abl/unknown_blanked.json" > /dev/null
    python "$RES/unknown_ablation.py" "$WORK/abl/unknown_full.json" "$WORK/abl/unknown_blanked.json" \
        --out "$RES/ablation_unknown.md" > /dev/null
}

# name|switches: what was tried on val for the benchmark goals that are not met (issue 15), each one change
# from its benchmark row's set-up (PIE_RUN or PCPA_RUN, observable inputs, seed 0 unless the name ends in
# _seed1), scored on the default split's val set with the benchmark row itself -> tries.md. Never scored on test.
TRIES=(
    "pie_observable|${PIE_RUN[*]} --inputs observable"
    "pie_observable_epochs10|${PIE_RUN[*]} --inputs observable --epochs 10"
    "pie_observable_every_step|${PIE_RUN[*]} --inputs observable --decoder-feature every_step"
    "pie_observable_epochs10_every_step|${PIE_RUN[*]} --inputs observable ${PIE_TRIED[*]}"
    "pie_observable_seed1|${PIE_RUN[*]} --inputs observable --seed 1"
    "pie_observable_epochs10_every_step_seed1|${PIE_RUN[*]} --inputs observable ${PIE_TRIED[*]} --seed 1"
    "pie_observable_epochs20_every_step|${PIE_RUN[*]} --inputs observable ${PIE_TRIED_20[*]}"
    "pie_observable_epochs20_every_step_seed1|${PIE_RUN[*]} --inputs observable ${PIE_TRIED_20[*]} --seed 1"
    "pcpa-beh_observable|${PCPA_RUN[*]} --no-train-all-pedestrians --inputs observable"
    "pcpa-beh_observable_epochs10|${PCPA_RUN[*]} --no-train-all-pedestrians --inputs observable --epochs 10"
    "pcpa-beh_observable_epochs10_traj0|${PCPA_RUN[*]} ${PCPA_BEH_TRIED[*]} --inputs observable"
    "pcpa-all_observable|${PCPA_RUN[*]} --inputs observable"
    "pcpa-all_observable_traj0|${PCPA_RUN[*]} --inputs observable --lambda-traj 0"
    "pcpa-all_observable_epochs10|${PCPA_RUN[*]} --inputs observable ${PCPA_ALL_TRIED[*]}"
    "pcpa-all_observable_epochs10_traj0|${PCPA_RUN[*]} --inputs observable --epochs 10 --lambda-traj 0"
    # the one that helped on val, and its benchmark row, again with seed 1: is the gain more than a seed's draw?
    "pcpa-all_observable_seed1|${PCPA_RUN[*]} --inputs observable --seed 1"
    "pcpa-all_observable_epochs10_seed1|${PCPA_RUN[*]} --inputs observable ${PCPA_ALL_TRIED[*]} --seed 1"
    "pcpa-all_observable_epochs20|${PCPA_RUN[*]} --inputs observable ${PCPA_ALL_TRIED_20[*]}"
    "pcpa-all_observable_epochs20_seed1|${PCPA_RUN[*]} --inputs observable ${PCPA_ALL_TRIED_20[*]} --seed 1"
    # issue 28: the JAAD_all model whose intention decoder also reads the decoded trajectory
    "pcpa-all_observable_epochs20_joint|${PCPA_RUN[*]} --inputs observable ${PCPA_ALL_TRIED_20[*]} ${PCPA_JOINT[*]}"
    "pcpa-all_observable_epochs20_joint_seed1|${PCPA_RUN[*]} --inputs observable ${PCPA_ALL_TRIED_20[*]} ${PCPA_JOINT[*]} --seed 1"
    # and from there (issue 28's F1 goal): the trajectory weighed as the ptinet runs weigh it, or twice the width
    "pcpa-all_observable_epochs20_joint_lambda10|${PCPA_RUN[*]} --inputs observable ${PCPA_ALL_TRIED_20[*]} ${PCPA_JOINT[*]} --lambda-traj 10"
    "pcpa-all_observable_epochs20_joint_hidden256|${PCPA_RUN[*]} --inputs observable ${PCPA_ALL_TRIED_20[*]} ${PCPA_JOINT[*]} --hidden 256 --decoder-hidden 256"
    # and the sample-level crossing head (one logit a sample, from F and the trajectory decoder's last state)
    "pcpa-all_observable_epochs20_joint_sample|${PCPA_RUN[*]} --inputs observable ${PCPA_ALL_TRIED_20[*]} ${PCPA_JOINT[*]} --crossing-head sample"
    "pcpa-all_observable_epochs20_joint_sample_seed1|${PCPA_RUN[*]} --inputs observable ${PCPA_ALL_TRIED_20[*]} ${PCPA_JOINT[*]} --crossing-head sample --seed 1"
    # and the steps' decoder kept, its BCE taken on each sample's highest step logit: the score the benchmark reads
    "pcpa-all_observable_epochs20_joint_window|${PCPA_RUN[*]} --inputs observable ${PCPA_ALL_TRIED_20[*]} ${PCPA_JOINT[*]} ${PTINET_WINDOW[*]}"
    "pcpa-all_observable_epochs20_joint_window_seed1|${PCPA_RUN[*]} --inputs observable ${PCPA_ALL_TRIED_20[*]} ${PCPA_JOINT[*]} ${PTINET_WINDOW[*]} --seed 1"
    # and a linear logit from the last observed step (ego, motion, box) added to the crossing head's (--crossing-wide)
    "pcpa-all_observable_epochs20_joint_wide|${PCPA_RUN[*]} --inputs observable ${PCPA_ALL_TRIED_20[*]} ${PCPA_JOINT[*]} --crossing-wide"
    "pcpa-all_observable_epochs20_joint_wide_seed1|${PCPA_RUN[*]} --inputs observable ${PCPA_ALL_TRIED_20[*]} ${PCPA_JOINT[*]} --crossing-wide --seed 1"
    # and twice as long again: 10 -> 20 epochs lifted val F1 0.68 -> 0.74 and 0.65 -> 0.68 (~21 min a run, two at once)
    "pcpa-all_observable_epochs40_joint|${PCPA_RUN[*]} --inputs observable --epochs 40 ${PCPA_JOINT[*]}"
    "pcpa-all_observable_epochs40_joint_seed1|${PCPA_RUN[*]} --inputs observable --epochs 40 ${PCPA_JOINT[*]} --seed 1"
    # it was not better, and its val BCE jumped between epochs (0.43 -> 0.74 at seed 0): at 20 epochs, a third of
    # the learning rate; and the crossing BCE unweighted (PCPA weighs classes; the threshold is chosen on val anyway)
    "pcpa-all_observable_epochs20_joint_lr3e-4|${PCPA_RUN[*]} --inputs observable ${PCPA_ALL_TRIED_20[*]} ${PCPA_JOINT[*]} --lr 3e-4"
    "pcpa-all_observable_epochs20_joint_lr3e-4_seed1|${PCPA_RUN[*]} --inputs observable ${PCPA_ALL_TRIED_20[*]} ${PCPA_JOINT[*]} --lr 3e-4 --seed 1"
    "pcpa-all_observable_epochs20_joint_unweighted|${PCPA_RUN[*]} --inputs observable ${PCPA_ALL_TRIED_20[*]} ${PCPA_JOINT[*]} ${PCPA_UNWEIGHTED[*]}"
    "pcpa-all_observable_epochs20_joint_unweighted_seed1|${PCPA_RUN[*]} --inputs observable ${PCPA_ALL_TRIED_20[*]} ${PCPA_JOINT[*]} ${PCPA_UNWEIGHTED[*]} --seed 1"
    # and from there (chosen, pcpa-all-e20ju): crossing weighed twice, between the class weight (about 5) and none;
    # and the BCE on each sample's highest step logit (the score the benchmark reads), unweighted
    "pcpa-all_observable_epochs20_joint_pos2|${PCPA_RUN[*]} --inputs observable ${PCPA_ALL_TRIED_20[*]} ${PCPA_JOINT[*]} ${PCPA_UNWEIGHTED[*]} --pos-weight 2"
    "pcpa-all_observable_epochs20_joint_pos2_seed1|${PCPA_RUN[*]} --inputs observable ${PCPA_ALL_TRIED_20[*]} ${PCPA_JOINT[*]} ${PCPA_UNWEIGHTED[*]} --pos-weight 2 --seed 1"
    "pcpa-all_observable_epochs20_joint_unweighted_window|${PCPA_RUN[*]} --inputs observable ${PCPA_ALL_TRIED_20[*]} ${PCPA_JOINT[*]} ${PCPA_UNWEIGHTED[*]} ${PTINET_WINDOW[*]}"
    "pcpa-all_observable_epochs20_joint_unweighted_window_seed1|${PCPA_RUN[*]} --inputs observable ${PCPA_ALL_TRIED_20[*]} ${PCPA_JOINT[*]} ${PCPA_UNWEIGHTED[*]} ${PTINET_WINDOW[*]} --seed 1"
    # and dropout 0.2 on the features before the decoders: the 40-epoch try's best val BCE came at epochs 16 and 9
    # (then it rose), and no try so far regularised beyond weight decay 1e-4
    "pcpa-all_observable_epochs20_joint_unweighted_dropout02|${PCPA_RUN[*]} --inputs observable ${PCPA_ALL_TRIED_20[*]} ${PCPA_JOINT[*]} ${PCPA_UNWEIGHTED[*]} --dropout 0.2"
    "pcpa-all_observable_epochs20_joint_unweighted_dropout02_seed1|${PCPA_RUN[*]} --inputs observable ${PCPA_ALL_TRIED_20[*]} ${PCPA_JOINT[*]} ${PCPA_UNWEIGHTED[*]} --dropout 0.2 --seed 1"
    # it was worse (0.720 / 0.711); and from pcpa-all-e20ju, training samples ending up to 90 frames before the
    # event, not 60 only: the earlier parts of the same tracks (16465 training samples against 9547; val keeps the benchmark's)
    "pcpa-all_observable_epochs20_joint_unweighted_tte90|${PCPA_RUN[*]} --inputs observable ${PCPA_ALL_TRIED_20[*]} ${PCPA_JOINT[*]} ${PCPA_UNWEIGHTED[*]} --train-max-time-to-event 90"
    "pcpa-all_observable_epochs20_joint_unweighted_tte90_seed1|${PCPA_RUN[*]} --inputs observable ${PCPA_ALL_TRIED_20[*]} ${PCPA_JOINT[*]} ${PCPA_UNWEIGHTED[*]} --train-max-time-to-event 90 --seed 1"
    # lower on the mean (0.687 / 0.740); and from pcpa-all-e20ju without the mirror augmentation: JAAD's car drives on
    # the right, so where a pedestrian stands left or right of it is a crossing cue that mirroring half the
    # training samples blurs
    "pcpa-all_observable_epochs20_joint_unweighted_nomirror|${PCPA_RUN[*]} --inputs observable ${PCPA_ALL_TRIED_20[*]} ${PCPA_JOINT[*]} ${PCPA_UNWEIGHTED[*]} --no-mirror"
    "pcpa-all_observable_epochs20_joint_unweighted_nomirror_seed1|${PCPA_RUN[*]} --inputs observable ${PCPA_ALL_TRIED_20[*]} ${PCPA_JOINT[*]} ${PCPA_UNWEIGHTED[*]} --no-mirror --seed 1"
    # worse at both seeds (0.677 / 0.695): the mirrored samples help. From pcpa-all-e20ju, half the batch (16): twice
    # the optimiser steps an epoch, each on fewer samples
    "pcpa-all_observable_epochs20_joint_unweighted_batch16|${PCPA_RUN[*]} --inputs observable ${PCPA_ALL_TRIED_20[*]} ${PCPA_JOINT[*]} ${PCPA_UNWEIGHTED[*]} --batch-size 16"
    "pcpa-all_observable_epochs20_joint_unweighted_batch16_seed1|${PCPA_RUN[*]} --inputs observable ${PCPA_ALL_TRIED_20[*]} ${PCPA_JOINT[*]} ${PCPA_UNWEIGHTED[*]} --batch-size 16 --seed 1"
    # worse at both (0.690 / 0.708). The sample-level crossing head, close to the steps head when both were weighted
    # (0.733 / 0.693 against 0.734 / 0.715), with the unweighted BCE that lifted the steps head
    "pcpa-all_observable_epochs20_joint_unweighted_sample|${PCPA_RUN[*]} --inputs observable ${PCPA_ALL_TRIED_20[*]} ${PCPA_JOINT[*]} ${PCPA_UNWEIGHTED[*]} --crossing-head sample"
    "pcpa-all_observable_epochs20_joint_unweighted_sample_seed1|${PCPA_RUN[*]} --inputs observable ${PCPA_ALL_TRIED_20[*]} ${PCPA_JOINT[*]} ${PCPA_UNWEIGHTED[*]} --crossing-head sample --seed 1"
    # higher on the mean by 0.002 (0.717 / 0.751), chosen, and below e20ju on test (pcpa-all-e20jus). From e20ju, the
    # trajectory weighed 3 times: without it crossing was worse (traj0), weighed 10 times too (lambda10, one seed)
    "pcpa-all_observable_epochs20_joint_unweighted_lambda3|${PCPA_RUN[*]} --inputs observable ${PCPA_ALL_TRIED_20[*]} ${PCPA_JOINT[*]} ${PCPA_UNWEIGHTED[*]} --lambda-traj 3"
    "pcpa-all_observable_epochs20_joint_unweighted_lambda3_seed1|${PCPA_RUN[*]} --inputs observable ${PCPA_ALL_TRIED_20[*]} ${PCPA_JOINT[*]} ${PCPA_UNWEIGHTED[*]} --lambda-traj 3 --seed 1"
    # worse at both (0.718 / 0.700). From e20ju, half the width (64 units, the realtime preset's): 256 was worse than
    # 128 (hidden256), the 40-epoch try's val BCE rose after epoch 16, and averaging the two e20ju seeds' probabilities
    # on val gave F1 0.733, no better than their mean (0.732; seed_ensemble_pcpa.md): a smaller model, not more members
    "pcpa-all_observable_epochs20_joint_unweighted_hidden64|${PCPA_RUN[*]} --inputs observable ${PCPA_ALL_TRIED_20[*]} ${PCPA_JOINT[*]} ${PCPA_UNWEIGHTED[*]} --hidden 64 --decoder-hidden 64"
    "pcpa-all_observable_epochs20_joint_unweighted_hidden64_seed1|${PCPA_RUN[*]} --inputs observable ${PCPA_ALL_TRIED_20[*]} ${PCPA_JOINT[*]} ${PCPA_UNWEIGHTED[*]} --hidden 64 --decoder-hidden 64 --seed 1"
    # worse at both (0.724 / 0.691). From e20ju, training samples every frame in place of the benchmark's 3 (`--train-stride 1`):
    # three times the samples from the same 30-60 frames before the event, as stride 2 in place of 16 helped the ptinet
    # protocol's windows (ablation.md's p3); tte90 added samples from earlier frames instead, a shifted task
    "pcpa-all_observable_epochs20_joint_unweighted_stride1|${PCPA_RUN[*]} --inputs observable ${PCPA_ALL_TRIED_20[*]} ${PCPA_JOINT[*]} ${PCPA_UNWEIGHTED[*]} --train-stride 1"
    "pcpa-all_observable_epochs20_joint_unweighted_stride1_seed1|${PCPA_RUN[*]} --inputs observable ${PCPA_ALL_TRIED_20[*]} ${PCPA_JOINT[*]} ${PCPA_UNWEIGHTED[*]} --train-stride 1 --seed 1"
    # lower on the mean (0.751 / 0.686, 0.719 against 0.732); val BCE lowest at epoch 8-9 of 20, then rising: the same
    # samples for 7 epochs, about e20ju's number of optimiser steps (26900 samples an epoch against 9547), so that what
    # differs from e20ju is the samples' density, not three times the training
    "pcpa-all_observable_epochs7_joint_unweighted_stride1|${PCPA_RUN[*]} --inputs observable --epochs 7 ${PCPA_JOINT[*]} ${PCPA_UNWEIGHTED[*]} --train-stride 1"
    "pcpa-all_observable_epochs7_joint_unweighted_stride1_seed1|${PCPA_RUN[*]} --inputs observable --epochs 7 ${PCPA_JOINT[*]} ${PCPA_UNWEIGHTED[*]} --train-stride 1 --seed 1"
    # lower on the mean too (0.739 / 0.695): denser samples do not help, at either length of training
    # From e20ju, started from the observable ptinet-protocol model of the same architecture (ptinet-e20esj, its seed for
    # each seed; trained on the ptinet windows at stride 2, whose trajectories and per-step crossing come from more
    # frames of the tracks than PCPA's samples), all of it fine-tuned; and with its encoders frozen, the decoders alone
    # trained on its features (issue 28 lists pretraining and a frozen encoder as not yet tried)
    "pcpa-all_observable_epochs20_joint_unweighted_from-e20esj|${PCPA_RUN[*]} --inputs observable ${PCPA_ALL_TRIED_20[*]} ${PCPA_JOINT[*]} ${PCPA_UNWEIGHTED[*]} --init-from $CKPT/benchmarks/best_ptinet-e20esj_observable_s0.pt"
    "pcpa-all_observable_epochs20_joint_unweighted_from-e20esj_seed1|${PCPA_RUN[*]} --inputs observable ${PCPA_ALL_TRIED_20[*]} ${PCPA_JOINT[*]} ${PCPA_UNWEIGHTED[*]} --init-from $CKPT/benchmarks/best_ptinet-e20esj_observable_s1.pt --seed 1"
    "pcpa-all_observable_epochs20_joint_unweighted_from-e20esj_frozen|${PCPA_RUN[*]} --inputs observable ${PCPA_ALL_TRIED_20[*]} ${PCPA_JOINT[*]} ${PCPA_UNWEIGHTED[*]} --init-from $CKPT/benchmarks/best_ptinet-e20esj_observable_s0.pt --freeze-encoders"
    "pcpa-all_observable_epochs20_joint_unweighted_from-e20esj_frozen_seed1|${PCPA_RUN[*]} --inputs observable ${PCPA_ALL_TRIED_20[*]} ${PCPA_JOINT[*]} ${PCPA_UNWEIGHTED[*]} --init-from $CKPT/benchmarks/best_ptinet-e20esj_observable_s1.pt --freeze-encoders --seed 1"
    # none better: fine-tuned whole 0.720 / 0.692, frozen 0.681 / 0.730 (means 0.706 and 0.706 against 0.732)
    # pcpa-all-e20ju itself at seeds 2 and 3, unchanged: how far its val F1 moves with the seed alone, the yardstick the
    # tries' differences from it (0.01-0.05) are read against (val only: its test row stays seeds 0 and 1)
    "pcpa-all_observable_epochs20_joint_unweighted_seed2|${PCPA_RUN[*]} --inputs observable ${PCPA_ALL_TRIED_20[*]} ${PCPA_JOINT[*]} ${PCPA_UNWEIGHTED[*]} --seed 2"
    "pcpa-all_observable_epochs20_joint_unweighted_seed3|${PCPA_RUN[*]} --inputs observable ${PCPA_ALL_TRIED_20[*]} ${PCPA_JOINT[*]} ${PCPA_UNWEIGHTED[*]} --seed 3"
    # 0.715 and 0.682: over seeds 0-3, 0.745, 0.719, 0.715, 0.682 (mean 0.715), as wide as every try's difference
)
# Issue 27 (the joint model on its own protocol), scored on the ptinet protocol's val windows -> tries_ptinet.md.
# The first two rows are the benchmark's own observable runs (benchmarks: ptinet_observable_s0/_s1), the base.
TRIES_PTINET=(
    "ptinet_observable|${MAIN[*]} --scheme default --inputs observable"
    "ptinet_observable_seed1|${MAIN[*]} --scheme default --inputs observable --seed 1"
    "ptinet_observable_epochs20_every_step|${MAIN[*]} --scheme default --inputs observable ${PTINET_E20ES[*]}"
    "ptinet_observable_epochs20_every_step_seed1|${MAIN[*]} --scheme default --inputs observable ${PTINET_E20ES[*]} --seed 1"
    # the joint claim: the intention decoder also reads the decoded trajectory
    "ptinet_observable_epochs20_every_step_joint|${MAIN[*]} --scheme default --inputs observable ${PTINET_E20ESJ[*]}"
    "ptinet_observable_epochs20_every_step_joint_seed1|${MAIN[*]} --scheme default --inputs observable ${PTINET_E20ESJ[*]} --seed 1"
    # the same two changes for the annotated model, whose base is main's own `default` run (val_default_ptinet.json)
    "ptinet_annotated_epochs20_every_step|${MAIN[*]} --scheme default ${PTINET_E20ES[*]}"
    "ptinet_annotated_epochs20_every_step_seed1|${MAIN[*]} --scheme default ${PTINET_E20ES[*]} --seed 1"
    "ptinet_annotated_epochs20_every_step_joint|${MAIN[*]} --scheme default ${PTINET_E20ES[*]} --crossing-reads-trajectory"
    "ptinet_annotated_epochs20_every_step_joint_seed1|${MAIN[*]} --scheme default ${PTINET_E20ES[*]} --crossing-reads-trajectory --seed 1"
    # issue 29's real-time model: main's set-up, narrower and with one encoder layer (what --preset realtime gives)
    "ptinet_annotated_hidden32_layers1|${MAIN[*]} --scheme default ${REALTIME_32[*]}"
    "ptinet_annotated_hidden32_layers1_seed1|${MAIN[*]} --scheme default ${REALTIME_32[*]} --seed 1"
    "ptinet_annotated_hidden64_layers1|${MAIN[*]} --scheme default ${REALTIME_64[*]}"
    "ptinet_annotated_hidden64_layers1_seed1|${MAIN[*]} --scheme default ${REALTIME_64[*]} --seed 1"
    "ptinet_annotated_hidden64|${MAIN[*]} --scheme default ${REALTIME_64L2[*]}"
    "ptinet_annotated_hidden64_seed1|${MAIN[*]} --scheme default ${REALTIME_64L2[*]} --seed 1"
    # the datum in issue 27: the pie row's model, trained on every pedestrian's trajectories, beat every
    # ptinet-protocol model's ADE on its test windows; main's annotated set-up with the bystanders' windows too
    # (their trajectories only: no crossing labels, unknown context). `run.sh ptinet_all` trains these.
    "ptinet_annotated_all|${MAIN[*]} --scheme default ${PTINET_ALL[*]}"
    "ptinet_annotated_all_seed1|${MAIN[*]} --scheme default ${PTINET_ALL[*]} --seed 1"
    # and its base, main's own set-up trained again beside it (the committed base runs predate the code record
    # and were trained on another host, where tries did not reproduce to 0.5 px)
    "ptinet_annotated_rerun|${MAIN[*]} --scheme default"
    "ptinet_annotated_rerun_seed1|${MAIN[*]} --scheme default --seed 1"
    # the crossing head trained on the per-window target, for main's annotated set-up (base: the rerun rows,
    # trained on this host) and the observable set-up of best val crossing (base: ..._joint)
    "ptinet_annotated_window|${MAIN[*]} --scheme default ${PTINET_WINDOW[*]}"
    "ptinet_annotated_window_seed1|${MAIN[*]} --scheme default ${PTINET_WINDOW[*]} --seed 1"
    "ptinet_observable_epochs20_every_step_joint_window|${MAIN[*]} --scheme default --inputs observable ${PTINET_E20ESJ[*]} ${PTINET_WINDOW[*]}"
    "ptinet_observable_epochs20_every_step_joint_window_seed1|${MAIN[*]} --scheme default --inputs observable ${PTINET_E20ESJ[*]} ${PTINET_WINDOW[*]} --seed 1"
)
# Tries that start from the weights of a TRIES run (--init-from), trained after those: the JAAD_beh model
# fine-tuned from the JAAD_all one, which already scores higher on JAAD_beh's val samples than any JAAD_beh model.
FROM_ALL=(--init-from "$RUNS/try_pcpa-all_observable/best.pt")
TRIES_AFTER=(
    "pcpa-beh_observable_from-all|${PCPA_RUN[*]} --no-train-all-pedestrians --inputs observable ${FROM_ALL[*]}"
    "pcpa-beh_observable_from-all_lr1e-4|${PCPA_RUN[*]} --no-train-all-pedestrians --inputs observable ${FROM_ALL[*]} --lr 1e-4"
    "pcpa-beh_observable_from-all_e10t0|${PCPA_RUN[*]} ${PCPA_BEH_TRIED[*]} --inputs observable ${FROM_ALL[*]}"
    # issue 28: fine-tuned at lr 1e-4 from the JAAD_all model of the same seed whose intention decoder reads the
    # decoded trajectory (the best JAAD_all model on val, tries.md)
    "pcpa-beh_observable_from-all-e20-joint_lr1e-4|${PCPA_RUN[*]} ${PCPA_BEH_FT[*]} --inputs observable --init-from $RUNS/try_pcpa-all_observable_epochs20_joint/best.pt"
    "pcpa-beh_observable_from-all-e20-joint_lr1e-4_seed1|${PCPA_RUN[*]} ${PCPA_BEH_FT[*]} --inputs observable --init-from $RUNS/try_pcpa-all_observable_epochs20_joint_seed1/best.pt --seed 1"
)

ptinet_row() {  # ptinet_row RUN TRY ARGS...: the ptinet-protocol row RUN (<set-up>_<inputs>) trained as MAIN with ARGS
    # at PTINET_SEEDS into benchmarks/best_RUN_s<seed>.pt; seeds 0 and 1 are the tries TRY and TRY_seed1 that chose
    # the set-up (the same switches), so their val reports in tries_ptinet/ come from these runs
    local run=$1 try=$2 seed; shift 2
    mkdir -p "$RUNS" "$RES/benchmarks" "$RES/tries_ptinet"
    for seed in $PTINET_SEEDS; do
        spawn "${run}_s$seed" "${MAIN[@]}" --scheme default "$@" --seed "$seed"
    done
    wait_all
    for seed in $PTINET_SEEDS; do
        python "$RES/slim_checkpoint.py" "$RUNS/${run}_s$seed/best.pt" "$CKPT/benchmarks/best_${run}_s$seed.pt"
    done
    evaluate "$CKPT/benchmarks/best_${run}_s0.pt" default ptinet val "$RES/tries_ptinet/$try.json"
    evaluate "$CKPT/benchmarks/best_${run}_s1.pt" default ptinet val "$RES/tries_ptinet/${try}_seed1.json"
    python "$RES/tries.py" "$RES/tries_ptinet" --out "$RES/tries_ptinet.md" --keep-earlier > /dev/null
}

ptinet_row_test() {  # ptinet_row_test RUN: each seed of ptinet_row's RUN scored on test (benchmarks.md's row)
    local run=$1 seed
    for seed in $PTINET_SEEDS; do
        evaluate "$CKPT/benchmarks/best_${run}_s$seed.pt" default ptinet test \
            "$RES/benchmarks/eval_ptinet_${run##*_}_${run%_*}-s$seed.json"
    done
    python "$RES/benchmarks.py" "$RES/benchmarks" --out "$RES/benchmarks.md" --readme README.md > /dev/null
}

ptinet_all() {  # issue 27: MAIN (annotated) with PTINET_ALL; PTINET_ALL_TEST=1 also scores it on test, once val
    # has chosen the set-up
    ptinet_row ptinet-all_annotated ptinet_annotated_all "${PTINET_ALL[@]}"
    if [ "${PTINET_ALL_TEST:-0}" = 1 ]; then
        ptinet_row_test ptinet-all_annotated
    fi
}

ptinet_all70() {  # issue 27's goal 4: ptinet_all's set-up on ptinet70 (the paper's split) at PTINET_SEEDS, scored on
    # its test split beside main's ptinet70 model and the paper's figures (summary.md's trajectory table)
    local seed suffix
    for seed in $PTINET_SEEDS; do
        spawn "ptinet70_all_s$seed" "${MAIN[@]}" "${PTINET_ALL[@]}" --scheme ptinet70 --seed "$seed"
    done
    wait_all
    for seed in $PTINET_SEEDS; do
        suffix=$(seed_suffix "$seed")
        python "$RES/slim_checkpoint.py" "$RUNS/ptinet70_all_s$seed/best.pt" "$CKPT/best_ptinet70_all$suffix.pt"
        evaluate "$CKPT/best_ptinet70_all$suffix.pt" ptinet70 ptinet test "$RES/eval_ptinet70_all${suffix}_ptinet.json"
    done
    python "$RES/summary.py" "$RES" > /dev/null
}

horizons() {  # issue 27's goal 4: SHORT and MIDDLE at PTINET_SEEDS on HORIZON_SPLITS, every seed at one commit (in
    # its checkpoint), each scored on val (what chooses them, summary.py) and on test; seed 0 replaces main_runs' one
    local split seed suffix alt
    for alt in h05 lh; do
        for split in $HORIZON_SPLITS; do
            for seed in $PTINET_SEEDS; do
                if [ "$alt" = h05 ]; then
                    spawn "${split}_h05_s$seed" "${SHORT[@]}" --scheme "$split" --seed "$seed"
                else
                    spawn "${split}_lh_s$seed" "${MIDDLE[@]}" --scheme "$split" --seed "$seed"
                fi
            done
        done
    done
    wait_all
    for alt in h05 lh; do
        for split in $HORIZON_SPLITS; do
            for seed in $PTINET_SEEDS; do
                suffix=$(seed_suffix "$seed")
                python "$RES/slim_checkpoint.py" "$RUNS/${split}_${alt}_s$seed/best.pt" "$CKPT/best_${split}_$alt$suffix.pt"
                score "${split}_$alt" "$split" "$suffix" ptinet
            done
        done
    done
    python "$RES/summary.py" "$RES" > /dev/null
}

pcpa_row() {  # pcpa_row RUN TRY ARGS...: the pcpa-protocol row RUN (<set-up>_<inputs>) trained as PCPA_RUN with ARGS
    # at SEEDS into benchmarks/best_RUN_s<seed>.pt, scored on val (seeds 0 and 1 are the tries TRY and TRY_seed1 that
    # chose it: the same switches) and on test (benchmarks.md's row)
    local run=$1 try=$2 seed name; shift 2
    mkdir -p "$RUNS" "$RES/benchmarks" "$RES/tries"
    for seed in $SEEDS; do
        spawn "${run}_s$seed" "${PCPA_RUN[@]}" "$@" --seed "$seed"
    done
    wait_all
    for seed in $SEEDS; do
        python "$RES/slim_checkpoint.py" "$RUNS/${run}_s$seed/best.pt" "$CKPT/benchmarks/best_${run}_s$seed.pt"
        name=$try; [ "$seed" = 0 ] || name=${try}_seed$seed
        evaluate "$CKPT/benchmarks/best_${run}_s$seed.pt" default pcpa val "$RES/tries/$name.json"
        evaluate "$CKPT/benchmarks/best_${run}_s$seed.pt" default pcpa test \
            "$RES/benchmarks/eval_pcpa_${run##*_}_${run%_*}-s$seed.json"
    done
    python "$RES/tries.py" "$RES/tries" --out "$RES/tries.md" --keep-earlier > /dev/null
    python "$RES/benchmarks.py" "$RES/benchmarks" --out "$RES/benchmarks.md" --readme README.md > /dev/null
}

pcpa_unweighted() {  # issue 28's JAAD_all F1 goal: pcpa-all-e20j with PCPA_UNWEIGHTED, which val chose (tries.md)
    pcpa_row pcpa-all-e20ju_observable pcpa-all_observable_epochs20_joint_unweighted --inputs observable \
        "${PCPA_ALL_TRIED_20[@]}" "${PCPA_JOINT[@]}" "${PCPA_UNWEIGHTED[@]}"
}

pcpa_sample() {  # issue 28's JAAD_all F1 goal: pcpa-all-e20ju with PCPA_SAMPLE, which val chose (tries.md)
    pcpa_row pcpa-all-e20jus_observable pcpa-all_observable_epochs20_joint_unweighted_sample --inputs observable \
        "${PCPA_ALL_TRIED_20[@]}" "${PCPA_JOINT[@]}" "${PCPA_UNWEIGHTED[@]}" "${PCPA_SAMPLE[@]}"
}

pcpa_ensemble() {  # issue 28: does averaging the two e20ju seeds' crossing probabilities lift val F1? -> seed_ensemble_pcpa.md
    python "$RES/seed_ensemble.py" "$SHARDS" "$RES"/benchmarks/best_pcpa-all-e20ju_observable_s{0,1}.pt --protocol pcpa \
        --out "$RES/seed_ensemble_pcpa.md" > /dev/null
}

ptinet_joint() {  # issue 27: the observable ptinet-e20es row with PTINET_E20ESJ, scored on test
    ptinet_row ptinet-e20esj_observable ptinet_observable_epochs20_every_step_joint --inputs observable "${PTINET_E20ESJ[@]}"
    ptinet_row_test ptinet-e20esj_observable
}

# The committed pcpa reports scored again from their committed checkpoints, nothing trained: after a change to
# how the benchmark is scored (issue 28: the val threshold of best per-sample F1, model/protocols.py), with the
# pcpa tries' val reports from their runs in $RUNS.
rescore_pcpa() {
    local json name inputs rest ckpt
    for json in "$RES"/benchmarks/eval_pcpa_*.json; do
        name=$(basename "$json" .json); name=${name#eval_pcpa_}  # INPUTS_RUN-sSEED, INPUTS_sSEED (pie) or the main model
        inputs=${name%%_*}; rest=${name#*_}
        case "$rest" in
            ptinet-windows) ckpt=$CKPT/best_default.pt ;;
            s[0-9]*) ckpt=$CKPT/benchmarks/best_pie_${inputs}_$rest.pt ;;
            *) ckpt=$CKPT/benchmarks/best_${rest%-s*}_${inputs}_${rest##*-}.pt ;;
        esac
        evaluate "$ckpt" default pcpa test "$json"
    done
    # A try whose run is gone is scored from the benchmark checkpoint copied from it (the same weights: its
    # val AUC is the try's to the last digit); one with neither keeps the threshold it was scored with.
    local -A copied=(
        [pcpa-all_observable]=$CKPT/benchmarks/best_pcpa-all_observable_s0.pt
        [pcpa-all_observable_seed1]=$CKPT/benchmarks/best_pcpa-all_observable_s1.pt
        [pcpa-all_observable_epochs10]=$CKPT/benchmarks/best_pcpa-all-e10_observable_s0.pt
        [pcpa-all_observable_epochs10_seed1]=$CKPT/benchmarks/best_pcpa-all-e10_observable_s1.pt
        [pcpa-all_observable_epochs20]=$CKPT/benchmarks/best_pcpa-all-e20_observable_s0.pt
        [pcpa-all_observable_epochs20_seed1]=$CKPT/benchmarks/best_pcpa-all-e20_observable_s1.pt
        [pcpa-beh_observable]=$CKPT/benchmarks/best_pcpa-beh_observable_s0.pt
        [pcpa-beh_observable_epochs10_traj0]=$CKPT/benchmarks/best_pcpa-beh-e10t0_observable_s0.pt
        [pcpa-all_observable_epochs20_joint]=$CKPT/benchmarks/best_pcpa-all-e20j_observable_s0.pt
        [pcpa-all_observable_epochs20_joint_seed1]=$CKPT/benchmarks/best_pcpa-all-e20j_observable_s1.pt
        [pcpa-beh_observable_from-all-e20-joint_lr1e-4]=$CKPT/benchmarks/best_pcpa-beh-ft-e20j_observable_s0.pt
        [pcpa-beh_observable_from-all-e20-joint_lr1e-4_seed1]=$CKPT/benchmarks/best_pcpa-beh-ft-e20j_observable_s1.pt
        [pcpa-all_observable_epochs20_joint_unweighted]=$CKPT/benchmarks/best_pcpa-all-e20ju_observable_s0.pt
        [pcpa-all_observable_epochs20_joint_unweighted_seed1]=$CKPT/benchmarks/best_pcpa-all-e20ju_observable_s1.pt
        [pcpa-all_observable_epochs20_joint_unweighted_sample]=$CKPT/benchmarks/best_pcpa-all-e20jus_observable_s0.pt
        [pcpa-all_observable_epochs20_joint_unweighted_sample_seed1]=$CKPT/benchmarks/best_pcpa-all-e20jus_observable_s1.pt
    )
    local names=("${!copied[@]}")
    for json in "$RES"/tries/pcpa-*.json; do names+=("$(basename "$json" .json)"); done
    for name in $(printf '%s\n' "${names[@]}" | sort -u); do
        json=$RES/tries/$name.json
        ckpt=$RUNS/try_$name/best.pt
        [ -f "$ckpt" ] || ckpt=${copied[$name]:-}
        if [ -z "$ckpt" ]; then
            echo "rescore_pcpa: $RUNS/try_$name is gone; $json keeps its earlier threshold" >&2
            continue
        fi
        evaluate "$ckpt" default pcpa val "$json"
    done
    python "$RES/tries.py" "$RES/tries" --out "$RES/tries.md" --keep-earlier > /dev/null
    python "$RES/benchmarks.py" "$RES/benchmarks" --out "$RES/benchmarks.md" --readme README.md > /dev/null
}

report_checkpoint() {  # report_checkpoint PROTOCOL JSON: the checkpoint a benchmarks/ report scores, from its name
    local name inputs rest
    name=$(basename "$2" .json); name=${name#eval_$1_}  # INPUTS_RUN-sSEED, INPUTS_sSEED (pie) or the main model
    inputs=${name%%_*}; rest=${name#*_}
    case "$rest" in
        ptinet-windows) echo "$CKPT/best_default.pt" ;;
        s[0-9]*) echo "$CKPT/benchmarks/best_pie_${inputs}_$rest.pt" ;;
        *) echo "$CKPT/benchmarks/best_${rest%-s*}_${inputs}_${rest##*-}.pt" ;;
    esac
}

rescore_published() {  # issue 46: every committed pcpa and pie test report scored again on the published code's
    # samples (PCPA: tracks of 76+ frames up to the event, 11 samples each) and windows (pie: tracks read across their
    # gaps), from the same checkpoints, the headline rows first; and the pie-e20es models on the published val windows
    local json protocol seed done=" " headline=(pcpa-all-e20ju pcpa-beh-ft-e20j pcpa-all-e20 pie-e20es)
    local run todo=()
    for run in "${headline[@]}"; do todo+=("$RES"/benchmarks/eval_p*_observable_$run-s[0-9].json); done
    todo+=("$RES"/benchmarks/eval_pcpa_*.json "$RES"/benchmarks/eval_pie_*.json)
    for json in "${todo[@]}"; do
        [[ "$done" == *" $json "* ]] && continue
        done+="$json "
        protocol=$(basename "$json"); protocol=${protocol#eval_}; protocol=${protocol%%_*}
        WHY="issue 46: rescored on the published $protocol set" \
            evaluate "$(report_checkpoint "$protocol" "$json")" default "$protocol" test "$json"
        if [[ "$json" == *_pie-e20es-s1.json ]]; then
            for seed in 0 1; do
                evaluate "$CKPT/benchmarks/best_pie-e20es_observable_s$seed.pt" default pie val \
                    "$RES/benchmarks/val_pie_observable_pie-e20es-s$seed.json"
            done
        fi
    done
    local model md
    for json in "$RES"/eval_*_pie.json; do  # the chosen ptinet-protocol models' pie rows (summary.md)
        model=$(basename "$json" _pie.json); model=${model#eval_}
        md=$([[ "$model" == *_s[0-9] ]] || echo "${json%.json}.md")
        WHY="issue 46: rescored on the published pie set" \
            evaluate "$CKPT/best_$model.pt" "${model%%_*}" pie test "$json" "$md"
    done
    python "$RES/summary.py" "$RES" > /dev/null
    python "$RES/benchmarks.py" "$RES/benchmarks" --out "$RES/benchmarks.md" > /dev/null  # README: the lead's
}

# Issue 27: selection on more than val's 29 clips. Each CV_TRIES set-up (name|switches, as TRIES_PTINET's rows less
# the scheme) trained once a fold of the default split's cross-validation folds (default_cv0..3 in
# data_manifest/jaad.json: three folds of its train and val clips train, the fourth is val; test stays test) and
# scored on that fold's val windows, never on test -> cv.md
CV_FOLDS=${CV_FOLDS:-0 1 2 3}
CV_TRIES=(
    "ptinet_annotated|${MAIN[*]}"
    "ptinet_annotated_window|${MAIN[*]} ${PTINET_WINDOW[*]}"
    # the joint claim on top of the window target: the intention decoder also reads the decoded trajectory
    "ptinet_annotated_window_joint|${MAIN[*]} ${PTINET_WINDOW[*]} --crossing-reads-trajectory"
    # a linear logit from the last observed step added to the crossing head's: on these folds a regularised
    # logistic regression averaged with the window_joint models' logits ranked windows better than either
    "ptinet_annotated_wide|${MAIN[*]} --crossing-wide"
    # both changes that closed some of the gap to the regression over the folds
    "ptinet_annotated_window_wide|${MAIN[*]} ${PTINET_WINDOW[*]} --crossing-wide"
)

cv() {
    mkdir -p "$RUNS" "$RES/cv"
    local row name fold
    for row in "${CV_TRIES[@]}"; do
        for fold in $CV_FOLDS; do
            [ -f "$RES/cv/${row%%|*}_f$fold.json" ] || spawn "cv_${row%%|*}_f$fold" ${row#*|} --split-scheme "default_cv$fold"
        done
    done
    wait_all
    for row in "${CV_TRIES[@]}"; do
        name=${row%%|*}
        for fold in $CV_FOLDS; do
            [ -f "$RES/cv/${name}_f$fold.json" ] \
                || evaluate "$RUNS/cv_${name}_f$fold/best.pt" "default_cv$fold" ptinet val "$RES/cv/${name}_f$fold.json"
        done
    done
    python "$RES/cv.py" "$RES/cv" --out "$RES/cv.md" > /dev/null
}

cv_blend() {  # could a linear crossing logit add to the network's? From cv's window_joint fold models -> cv_blend.md
    python "$RES/cv_blend.py" "$SHARDS" --checkpoint "$RUNS/cv_ptinet_annotated_window_joint_f{fold}/best.pt" \
        --folds $CV_FOLDS --out "$RES/cv_blend.md" > /dev/null
}

ece_floor() {  # each test ECE beside its sampling floor and a Platt map fitted on test (reports only) -> ece_floor.md
    python "$RES/ece_floor.py" "$RES"/benchmarks/eval_ptinet_*-s[0-9].json --out "$RES/ece_floor.md" > /dev/null
}

train_tries() {  # train_tries ROW...: each row's run, then wait for them all
    local row name switches
    for row in "$@"; do
        name=${row%%|*}; switches=${row#*|}
        spawn "try_$name" $switches  # seed 0 (SIZE) unless the row says --seed
    done
    wait_all
}

tries() {
    mkdir -p "$RUNS" "$RES/tries"
    local row name todo after
    mapfile -t todo < <(untried "$RES/tries" "${TRIES[@]}")
    mapfile -t after < <(untried "$RES/tries" "${TRIES_AFTER[@]}")
    train_tries "${todo[@]}"
    train_tries "${after[@]}"
    for row in "${todo[@]}" "${after[@]}"; do
        name=${row%%|*}
        evaluate "$RUNS/try_$name/best.pt" default "${name%%[-_]*}" val "$RES/tries/$name.json"
    done
    python "$RES/tries.py" "$RES/tries" --out "$RES/tries.md" --keep-earlier > /dev/null
}

[ "$WHAT" = ece_floor ] || [ -n "${SHARDS_READY:-}" ] || shards  # ece_floor reads the committed reports alone
case "$WHAT" in
    main) main_runs ;;
    seeds) seeds ;;
    evaluate) evaluations ;;
    benchmarks) benchmarks ;;
    ablations) ablations ;;
    unknown) unknown ;;
    tries) tries ;;
    calibrate) calibrated ;;
    tries_ptinet) tries_ptinet ;;
    realtime) realtime ;;
    rescore_pcpa) rescore_pcpa ;;
    rescore_published) rescore_published ;;
    ptinet_joint) ptinet_joint ;;
    ptinet_all) ptinet_all ;;
    ptinet_all70) ptinet_all70 ;;
    horizons) horizons ;;
    default_readers) default_readers ;;
    cv) cv ;;
    cv_blend) cv_blend ;;
    ece_floor) ece_floor ;;
    pcpa_unweighted) pcpa_unweighted ;;
    pcpa_sample) pcpa_sample ;;
    pcpa_ensemble) pcpa_ensemble ;;
    all) main_runs; seeds; ablations; unknown ;;
    *) echo "usage: run.sh [all|main|seeds|evaluate|benchmarks|ablations|unknown|tries|tries_ptinet|calibrate|realtime|rescore_pcpa|rescore_published|ptinet_joint|ptinet_all|ptinet_all70|horizons|default_readers|cv|cv_blend|ece_floor|pcpa_unweighted|pcpa_sample|pcpa_ensemble]" >&2; exit 2 ;;
esac
