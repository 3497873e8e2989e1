"""evo's APE of a trajectory against a CARMEN log's own poses, on the log's own stamps.

usage: evo_ape_carmen.py LOG(.gz) TRAJECTORY.tum  ->  {"rmse_m": ..., "pairs": ...}

The reference is written from the log's FLASER lines as they are (pose fields, ipc_timestamp),
so a trajectory whose stamps were not the log's would not associate with it.
"""

import gzip
import json
import math
import sys
import tempfile

from evo.core import metrics, sync
from evo.tools import file_interface


def reference_tum(log_path, out):
    opener = gzip.open if log_path.endswith(".gz") else open
    with opener(log_path, "rt") as log:
        for line in log:
            if not line.startswith("FLASER"):
                continue
            f = line.split()
            n = int(f[1])
            x, y, theta = map(float, f[n + 2 : n + 5])
            stamp = f[n + 8]
            out.write(f"{stamp} {x} {y} 0 0 0 {math.sin(theta / 2)} {math.cos(theta / 2)}\n")


def main():
    log_path, trajectory_path = sys.argv[1], sys.argv[2]
    with tempfile.NamedTemporaryFile("w", suffix=".tum", delete=False) as ref_file:
        reference_tum(log_path, ref_file)
    ref = file_interface.read_tum_trajectory_file(ref_file.name)
    est = file_interface.read_tum_trajectory_file(trajectory_path)
    ref, est = sync.associate_trajectories(ref, est)
    est.align(ref)
    ape = metrics.APE(metrics.PoseRelation.translation_part)
    ape.process_data((ref, est))
    print(json.dumps({"rmse_m": ape.get_statistic(metrics.StatisticsType.rmse), "pairs": ref.num_poses}))


if __name__ == "__main__":
    main()
