"""Every zoo model's outputs on example inputs, saved to argv[1] (.npz): run under two code trees and compare."""
import sys, torch, numpy as np
from model.network.checkpoint import load_checkpoint, model_from_checkpoint
from model.serving.export import example_inputs, input_names
from model.zoo import resolve
torch.manual_seed(0)
out = {}
for name in ("ptinet-observable", "ptinet-annotated", "pie-observable", "pcpa-all-observable", "realtime-observable"):
    model, config = model_from_checkpoint(load_checkpoint(resolve(name)))
    args = example_inputs(model, config.obs_len, rows=5)
    batch = dict(zip(input_names(model), args))
    with torch.no_grad():
        o = model(batch, horizon=45, sample=False)
    out[name] = torch.cat([o["boxes"].flatten(), o["cross_logit"].double().flatten()]).numpy()
np.savez(sys.argv[1], **out)
