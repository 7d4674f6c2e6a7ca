#!/usr/bin/env bash
# Does a study's training give the same weights at two commits? Trains the study's first run, as run_study.py
# would (its settings, read from the study file of the current checkout), for 2 epochs on small synthetic shards
# in a worktree of each commit and compares the last checkpoints tensor by tensor.
# Usage: same_training.sh OLD_COMMIT NEW_COMMIT [STUDY, default try_pie-e30es_observable]
set -euo pipefail
old=$1 new=$2 name=${3:-try_pie-e30es_observable} repo=$(git rev-parse --show-toplevel) tmp=$(mktemp -d)
trap 'git -C "$repo" worktree remove --force "$tmp/old"; git -C "$repo" worktree remove --force "$tmp/new"; rm -rf "$tmp"' EXIT
git -C "$repo" worktree add -q --detach "$tmp/old" "$old"
git -C "$repo" worktree add -q --detach "$tmp/new" "$new"
PYTHONPATH="$tmp/new:$tmp/new/tests" python -c "from model_shards import make_shards; make_shards('$tmp/shards', tracks=12, length=120)"
for tree in old new; do
  mapfile -t argv < <(PYTHONPATH="$repo/experiments" python - "$name" "$tmp" "$tree" <<'PY'
import sys
import run_study as study
name, tmp, tree = sys.argv[1:]
s = study.load(name)
s.fields = {**s.fields, "epochs": 2, "progress": False}
argv = study.runs_of(s, study.Dirs(work=f"{tmp}/work", shards=f"{tmp}/shards"))[0].train[2:]  # past "ptinet train"
argv[argv.index("--out") + 1] = f"{tmp}/run_{tree}"
print("\n".join(argv))
PY
)
  (cd "$tmp/$tree" && OMP_NUM_THREADS=1 PYTHONPATH="$tmp/$tree" python -m cli train "${argv[@]}" >/dev/null)
done
python - "$tmp" <<'PY'
import sys, torch
a, b = (torch.load(f"{sys.argv[1]}/run_{t}/last.pt", weights_only=False)["model"] for t in ("old", "new"))
same = a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
print(f"{len(a)} tensors; {'bit-equal' if same else 'DIFFERENT: ' + str([k for k in a if k not in b or not torch.equal(a[k], b[k])][:5])}")
sys.exit(0 if same else 1)
PY
