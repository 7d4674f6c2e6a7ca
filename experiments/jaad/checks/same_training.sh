#!/usr/bin/env bash
# Does a study's training give the same weights at two commits? Trains the pie base's settings
# (try_pie-e30es_observable, 2 epochs) on small synthetic shards in a worktree of each commit and
# compares the last checkpoints tensor by tensor. Usage: same_training.sh OLD_COMMIT NEW_COMMIT
set -euo pipefail
old=$1 new=$2 repo=$(git rev-parse --show-toplevel) tmp=$(mktemp -d)
trap 'git -C "$repo" worktree remove --force "$tmp/old"; git -C "$repo" worktree remove --force "$tmp/new"; rm -rf "$tmp"' EXIT
git -C "$repo" worktree add -q --detach "$tmp/old" "$old"
git -C "$repo" worktree add -q --detach "$tmp/new" "$new"
PYTHONPATH="$tmp/new:$tmp/new/tests" python -c "from model_shards import make_shards; make_shards('$tmp/shards', tracks=12, length=120)"
args=(--preset paper --set hidden=128 --set decoder_hidden=128 --set batch_size=32 --set lr=0.001 --set epochs=2
      --set threads=1 --set progress=false --set trajectory_output=residual_cv --set use_vae=false
      --set trajectory=displacement --set mirror=true --set lambda_traj=10 --set best_by=val_ade
      --set decoder_feature=every_step --set scheme=default --set protocol=pie --set inputs=observable --seed 2)
for tree in old new; do
  (cd "$tmp/$tree" && OMP_NUM_THREADS=1 PYTHONPATH="$tmp/$tree" python -m cli train "$tmp/shards" --out "$tmp/run_$tree" "${args[@]}" >/dev/null)
done
python - "$tmp" <<'PY'
import sys, torch
a, b = (torch.load(f"{sys.argv[1]}/run_{t}/last.pt", weights_only=False)["model"] for t in ("old", "new"))
same = a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
print(f"{len(a)} tensors; {'bit-equal' if same else 'DIFFERENT: ' + str([k for k in a if k not in b or not torch.equal(a[k], b[k])][:5])}")
sys.exit(0 if same else 1)
PY
