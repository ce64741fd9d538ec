"""Loads touchtrack auto-encoder weights exported with `touchtrack train export-torch` into the
PyTorch reference model (`autoencoder_torch.py`), runs the exported check input, and compares
with touchtrack's reconstruction; then saves the PyTorch state dict for the way back.

    python autoencoder_weights_check.py WEIGHTS.safetensors CONFIG.json OUT.safetensors
"""
import json
import sys

import torch
from safetensors.torch import load_file, save_file

from autoencoder_torch import AE

weights, config, out = sys.argv[1], sys.argv[2], sys.argv[3]
arch = json.load(open(config))["architecture"]
t = load_file(weights)
x, expected = t.pop("check.input"), t.pop("check.output")
model = AE(arch["input"], arch["keypoints"], arch["blocks"], arch["width"], arch["blob_sigma"])
missing, unexpected = model.load_state_dict(t, strict=False)
assert not unexpected and all(k in ("gx", "gy") for k in missing), (missing, unexpected)
with torch.no_grad():
    y = model(x)
diff = (y - expected).abs().max().item()
state = {k: v.contiguous() for k, v in model.state_dict().items() if k not in ("gx", "gy")}
save_file(state, out)
print(json.dumps({"max_abs_diff": diff, "tensors": len(state), "ok": diff <= 1e-5}))
sys.exit(0 if diff <= 1e-5 else 1)
