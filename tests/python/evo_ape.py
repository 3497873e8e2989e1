"""evo's APE of an estimated trajectory against a reference, both TUM files, as evo_ape does.

usage: evo_ape.py REF.tum EST.tum none|se2|se2-scale T_MAX_DIFF_S
    ->  {"rmse_m", "mean_m", "median_m", "std_m", "min_m", "max_m", "pairs"}

se2 is evo_ape's --align, se2-scale --align --correct_scale (Umeyama on the associated poses).
"""

import json
import sys

from evo.core import metrics, sync
from evo.tools import file_interface


def main():
    ref_path, est_path, align, t_max_diff = sys.argv[1], sys.argv[2], sys.argv[3], float(sys.argv[4])
    ref = file_interface.read_tum_trajectory_file(ref_path)
    est = file_interface.read_tum_trajectory_file(est_path)
    ref, est = sync.associate_trajectories(ref, est, max_diff=t_max_diff)
    if align != "none":
        est.align(ref, correct_scale=(align == "se2-scale"))
    ape = metrics.APE(metrics.PoseRelation.translation_part)
    ape.process_data((ref, est))
    stat = metrics.StatisticsType
    out = {f"{name}_m": ape.get_statistic(getattr(stat, name)) for name in ["rmse", "mean", "median", "std", "min", "max"]}
    out["pairs"] = ref.num_poses
    print(json.dumps(out))


if __name__ == "__main__":
    main()
