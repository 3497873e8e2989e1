"""A `bindsim export --to safetensors` folder as a PyTorch Dataset of paired samples.

usage: python3 examples/torch_dataset.py TENSORS_DIR [SPLIT]

Needs numpy and safetensors (`pip install numpy safetensors`). torch is optional: with it the
dataset is a `torch.utils.data.Dataset` and a `DataLoader` draws the batch; without it the
same class is a plain sequence and the batch is stacked with numpy.

Each sample is one `/pairing` record: for every modality the member frame's heatmap as float32
in [0, 1] (`[H, W]`: H range bins, row 0 nearest; W azimuth bins, column 0 the sensor's
right), and the ground-truth base pose (x m, y m, yaw rad) of the first modality's frame.
"""

import json
import sys
from pathlib import Path

import numpy as np
from safetensors.numpy import load_file

try:
    import torch
    from torch.utils.data import DataLoader, Dataset
except ImportError:
    torch = None
    Dataset = object


class PairedHeatmaps(Dataset):
    """The paired samples of an export, optionally of one split (`train`, `val`, `eval`)."""

    def __init__(self, root, modalities=("lidar", "radar", "sonar"), split=None):
        index = json.loads(Path(root, "index.json").read_text())
        self.modalities = [m for m in modalities if m in index["heatmaps"]]
        split_of = {s["index"]: s["split"] for s in index["sequences"]}
        # Whole shards in memory; for exports larger than memory, open each file with
        # safetensors.safe_open and read the frames a sample needs.
        self.shards = [load_file(str(Path(root, s["file"]))) for s in index["shards"]]
        self.samples = []
        for k, t in enumerate(self.shards):
            for i in range(len(t.get("pairing.t_ns", []))):
                if split is not None and split_of[int(t["pairing.sequence"][i])] != split:
                    continue
                if all(t[f"pairing.{m}"][i] >= 0 for m in self.modalities):
                    self.samples.append((k, i))

    def __len__(self):
        return len(self.samples)

    def __getitem__(self, n):
        k, i = self.samples[n]
        t = self.shards[k]
        frame = {m: int(t[f"pairing.{m}"][i]) for m in self.modalities}
        sample = {m: t[f"{m}.heatmaps"][frame[m]].astype(np.float32) / 255.0 for m in self.modalities}
        first = self.modalities[0]
        sample["pose"] = t[f"{first}.pose"][frame[first]]
        return sample


def main():
    root = sys.argv[1]
    split = sys.argv[2] if len(sys.argv) > 2 else None
    dataset = PairedHeatmaps(root, split=split)
    print(f"{len(dataset)} samples, modalities {', '.join(dataset.modalities)}")
    if torch is not None:
        batch = next(iter(DataLoader(dataset, batch_size=8, shuffle=True)))
    else:
        items = [dataset[n] for n in range(min(8, len(dataset)))]
        batch = {key: np.stack([item[key] for item in items]) for key in items[0]}
    for key, value in batch.items():
        print(key, tuple(value.shape))


if __name__ == "__main__":
    main()
