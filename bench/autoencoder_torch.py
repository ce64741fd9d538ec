"""One training epoch of the keypoint auto-encoder in PyTorch (CPU), the same architecture and
data as `touchtrack bench autoencoder`: contact frames of the training sequences (even index per
shape), background-subtracted (mean of the first 60 contact-free frames) and divided by 32;
ResNet-style encoder, spatial soft-argmax keypoints, Gaussian blobs, convolutional decoder;
L2 loss, Adam 1e-3. Prints one JSON object."""
import glob
import json
import os
import sys
import time

import numpy as np
import torch
import torch.nn as nn
from PIL import Image


def load(root, limit):
    by_shape = {}
    for f in sorted(glob.glob(os.path.join(root, "**", "seq", "seq_*.json"), recursive=True)):
        by_shape.setdefault(os.path.dirname(os.path.dirname(f)), []).append(f)
    imgs = []
    for files in by_shape.values():
        for k, f in enumerate(files):
            if k % 2 == 1:
                continue
            r = json.load(open(f))
            d = f[:-5]
            frames = [np.asarray(Image.open(os.path.join(d, f"{i:04d}.png")).convert("RGB"), dtype=np.float32) for i in range(len(r["contact_flag"]))]
            bg = np.mean([frames[i] for i in range(60) if r["contact_flag"][i] == 0], axis=0)
            imgs += [(frames[i] - bg) / 32.0 for i in range(len(frames)) if r["contact_flag"][i] == 1]
    x = np.stack(imgs[:limit]).transpose(0, 3, 1, 2)
    return torch.from_numpy(np.ascontiguousarray(x))


class Block(nn.Module):
    def __init__(self, cin, cout, stride):
        super().__init__()
        self.c1 = nn.Conv2d(cin, cout, 3, stride, 1)
        self.c2 = nn.Conv2d(cout, cout, 3, 1, 1)
        self.skip = nn.Conv2d(cin, cout, 1, stride, 0) if stride != 1 or cin != cout else None

    def forward(self, x):
        y = self.c2(torch.relu(self.c1(x)))
        return torch.relu(y + (self.skip(x) if self.skip is not None else x))


class AE(nn.Module):
    def __init__(self, size, k, blocks, w, sigma=0.15):
        super().__init__()
        self.stem = nn.Conv2d(3, w, 3, 1, 1)
        enc = []
        for s, n in enumerate(blocks):
            for b in range(n):
                enc.append(Block(w, w, 2 if s > 0 and b == 0 else 1))
        self.enc = nn.Sequential(*enc)
        self.head = nn.Conv2d(w, k, 1)
        self.dec_stem = nn.Conv2d(k, w, 3, 1, 1)
        self.dec = nn.ModuleList([nn.Sequential(*[Block(w, w, 1) for _ in range(n)]) for n in blocks])
        self.out = nn.Conv2d(w, 3, 3, 1, 1)
        m = size >> (len(blocks) - 1)
        c = (torch.arange(m, dtype=torch.float32) + 0.5) / m * 2 - 1
        self.register_buffer("gx", c.repeat(m))
        self.register_buffer("gy", c.repeat_interleave(m))
        self.m, self.sigma = m, sigma

    def forward(self, x):
        h = self.enc(torch.relu(self.stem(x)))
        maps = self.head(h)
        b, k = maps.shape[:2]
        p = torch.softmax(maps.reshape(b, k, -1), -1)
        kx, ky = (p * self.gx).sum(-1, keepdim=True), (p * self.gy).sum(-1, keepdim=True)
        blobs = torch.exp(-((self.gx - kx) ** 2 + (self.gy - ky) ** 2) / (2 * self.sigma ** 2)).reshape(b, k, self.m, self.m)
        h = torch.relu(self.dec_stem(blobs))
        for s, stage in enumerate(self.dec):
            h = stage(h)
            if s + 1 < len(self.dec):
                h = nn.functional.interpolate(h, scale_factor=2, mode="nearest")
        return self.out(h)


def main():
    root, limit, preset, threads = sys.argv[1], int(sys.argv[2]), sys.argv[3], int(sys.argv[4])
    torch.set_num_threads(threads)
    torch.manual_seed(0)
    x = load(root, limit)
    blocks, w = ([2, 2, 2], 24) if preset == "paper" else ([1, 1, 1], 8)
    net = AE(x.shape[-1], 1, blocks, w)
    opt = torch.optim.Adam(net.parameters(), 1e-3)
    batch = 32
    t = time.perf_counter()
    perm = torch.randperm(len(x))
    for i in range(0, len(x), batch):
        xb = x[perm[i:i + batch]]
        loss = ((net(xb) - xb) ** 2).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
    s = time.perf_counter() - t
    print(json.dumps({"framework": f"pytorch {torch.__version__} CPU", "preset": preset, "images": len(x), "batch": batch, "threads": threads,
                      "epoch_seconds": s, "step_seconds": s / ((len(x) + batch - 1) // batch)}))


if __name__ == "__main__":
    main()
