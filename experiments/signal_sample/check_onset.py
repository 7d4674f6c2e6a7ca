"""onset_windows against the sample's annotations: per split, windows, onset windows by boxes, by decision_point, and
how many disagree (shards and sample from bench_visual_cue.build_shards in /tmp/w45)."""
import sys, json
sys.path.insert(0, 'bench')
from pathlib import Path
from dataclasses import replace
import numpy as np
import xml.etree.ElementTree as ET
from bench_visual_cue import train_config
from model.windows.cut import onset_windows
from model.training.train import _data
cfg = train_config(Path('/tmp/w45/shards'), Path('/tmp/w45/x'), visual=('crop',), seed=0, epochs=1, threads=1)
go = {}
for f in Path('/tmp/w45/JAAD/annotations_attributes').glob('*.xml'):
    for p in ET.parse(f).getroot().iter('pedestrian'):
        go[p.get('id')] = int(p.get('decision_point'))
for split in ('val', 'test'):
    d = _data(replace(cfg, val_split=split), progress=False)
    w = d.val
    on = onset_windows(w)
    m, n = w.spec.obs_len, d.horizon
    ref = np.array([g >= 0 and ff + m - 1 <= g < ff + m - 1 + n for g, ff in ((go[p], f) for p, f in zip(w.ped_id, w.first_frame))])
    print(split, len(w), on.sum(), ref.sum(), (on != ref).sum())
