"""One visual (crop) model of bench/bench_visual_cue.py's configuration, trained on the signal sample's shards in
/tmp/w45/shards (the bench's build_shards, 12 clips x 150 frames, no flow) and scored on the val windows:
the tries behind bench_visual_cue.md's choice. Usage: try_val.py NAME READS_CROSSING(0/1) EPOCHS SEED."""
import sys, time, json
sys.path.insert(0, 'bench')
from pathlib import Path
from bench_visual_cue import train_config, score
from model.training.train import run_train
name, reads, epochs, seed = sys.argv[1], sys.argv[2] == "1", int(sys.argv[3]), int(sys.argv[4])
cfg = train_config(Path('/tmp/w45/shards'), Path(f'/tmp/w45/runs/{name}'), visual=('crop',), seed=seed, epochs=epochs,
                   threads=1, reads_crossing=reads)
t = time.time()
r = run_train(cfg)
out = {"name": name, "train_s": time.time() - t}
for split in ("val",):
    s = score(r.best, split=split)
    out[split] = {k: s[k] for k in ("ade", "fde", "f1", "cv_ade", "ade_onset", "cv_ade_onset", "fde_onset", "n_onset")}
print(json.dumps(out))
