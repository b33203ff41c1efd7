#!/usr/bin/env bash
# Train the ablation models of the paper's Table 3 with one shared budget: the full model and the
# models without the adversarial loss, without view canonicalization and without structure
# canonicalization, each for the same number of steps, with the same seed, data and split (the
# built-in split, so the evaluation's test clips are never trained on).
#
# Usage:
#   benchmarks/train_ablations.sh [STEPS] [CONFIG] [PREFIX] [extra `mocanet-anim train` options...]
#
#   STEPS   training steps of every model (default 2000)
#   CONFIG  training config (default configs/default.toml)
#   PREFIX  run folders are PREFIX_full, PREFIX_no_adv, PREFIX_no_vc, PREFIX_no_sc (default runs/abl)
#
# A run folder already trained to STEPS is kept; one with an earlier checkpoint is resumed.
# Set MOCANET_ANIM to the command to use (default: mocanet-anim, else
# .venv/bin/mocanet-anim). The last line printed is the evaluate command that adds the rows:
#
#   mocanet-anim evaluate --model M.safetensors --lifter runs/lifter.safetensors \
#       --ablations runs/abl_full,runs/abl_no_adv,runs/abl_no_vc,runs/abl_no_sc -o docs/RESULTS.md
set -euo pipefail

STEPS="${1:-2000}"
CONFIG="${2:-configs/default.toml}"
PREFIX="${3:-runs/abl}"
shift $(( $# < 3 ? $# : 3 ))

if ! [[ "$STEPS" =~ ^[1-9][0-9]*$ ]]; then
    echo "error: STEPS must be a positive whole number, got '$STEPS'" >&2
    exit 2
fi
if [[ ! -f "$CONFIG" ]]; then
    echo "error: training config '$CONFIG' not found" >&2
    exit 2
fi
if [[ -n "${MOCANET_ANIM:-}" ]]; then
    read -r -a CLI <<< "$MOCANET_ANIM"
elif command -v mocanet-anim > /dev/null; then
    CLI=(mocanet-anim)
else
    CLI=(.venv/bin/mocanet-anim)
fi
mkdir -p "$(dirname "$PREFIX")"

runs=()
for variant in full no_adv no_vc no_sc; do
    dir="${PREFIX}_${variant}"
    runs+=("$dir")
    flag=()
    [[ "$variant" != full ]] && flag=("--${variant//_/-}")
    done_steps=0
    if [[ -f "$dir/checkpoints/latest.json" ]]; then
        done_steps=$(python3 -c 'import json,sys; print(json.load(open(sys.argv[1]))["step"])' "$dir/checkpoints/latest.json")
    fi
    if (( done_steps >= STEPS )); then
        echo "== $variant: $dir is trained to step $done_steps, kept"
        continue
    fi
    if [[ -f "$dir/config.toml" ]]; then
        echo "== $variant: resuming $dir"
        "${CLI[@]}" train --resume "$dir" --set "max_steps=$STEPS" "$@"
    else
        echo "== $variant: training $STEPS steps into $dir"
        "${CLI[@]}" train --config "$CONFIG" "${flag[@]}" --set "max_steps=$STEPS" --set 'split="builtin"' \
            -o "$dir" "$@"
    fi
done

joined="$(IFS=,; echo "${runs[*]}")"
echo "evaluate with: mocanet-anim evaluate --ablations $joined -o docs/RESULTS.md"
